"""Camera files written by other tools, read into a :class:`~cableref.vision.Camera`.

Read:

- ``camera.toml`` (cableref's own; :mod:`cableref.vision.camera_model`);
- ROS ``camera_info`` YAML, as ``camera_calibration`` and ``camera_calibration_parsers`` write it
  (``image_width``, ``image_height``, ``camera_matrix: {rows, cols, data}``,
  ``distortion_model``, ``distortion_coefficients``, ...), models ``plumb_bob`` and
  ``rational_polynomial``; and a ``CameraInfo`` message as ``rostopic echo`` / ``ros2 topic echo``
  print it (``width``, ``height``, ``K`` or ``k``, ``D`` or ``d``, ``distortion_model``);
- OpenCV FileStorage files (YAML, XML, JSON, gzipped) with ``camera_matrix`` and
  ``distortion_coefficients``, such as those of OpenCV's calibration sample and tutorial.

Written: ``camera.toml`` and ROS ``camera_info`` YAML (:func:`ros_yaml_text`).

Recognised and refused with a message that names them: Kalibr camchains, the fisheye
(``equidistant``) model of ROS and of OpenCV's tutorial, and distortion models cableref's pinhole
pose sensor does not have. Every problem with a file is a :class:`ConfigError` that names the file,
its format and the key at fault; OpenCV's and PyYAML's exceptions never leave this module.

Why PyYAML for YAML and FileStorage only for XML: OpenCV 5.1's FileStorage parses a ROS file
(measured: the ``camera_matrix`` node is a map of ``rows, cols, data``), but a matrix without
OpenCV's ``dt`` key makes ``FileNode.mat()`` fail with ``(-215:Assertion failed) !dt.empty()``,
the crash of issue 14, so the matrices have to be read key by key anyway. PyYAML reads both formats
into plain dicts once OpenCV's ``%YAML:1.0`` directive is dropped and its ``!!opencv-matrix`` tag
is given a constructor, so one validating code path serves both.
"""

from __future__ import annotations

import gzip
import io
import math
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from cableref.base.errors import ConfigError
from cableref.base.files import MAX_INPUT_BYTES, atomic_write_text, read_input_bytes

if TYPE_CHECKING:  # the model imports this module to read its files; this one builds its class
    from cableref.vision.camera_model import Camera

ROS = "ROS camera_info YAML"
ROS_MSG = "ROS CameraInfo message"
OPENCV = "OpenCV calibration file"
KALIBR = "Kalibr camchain"

#: ROS distortion models and the number of coefficients cableref takes from each (OpenCV order).
ROS_MODELS = {"plumb_bob": 5, "rational_polynomial": 8}

_OPENCV_MATRIX = "opencv-matrix"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also builds OpenCV's ``!!opencv-matrix`` nodes (as tagged dicts)."""


def _construct_opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
    if not isinstance(node, yaml.MappingNode):
        raise yaml.constructor.ConstructorError(
            None, None, "an !!opencv-matrix must be a mapping", node.start_mark
        )
    d: dict[str, Any] = dict(loader.construct_mapping(node, deep=True))
    d["type_id"] = _OPENCV_MATRIX
    return d


for _tag in ("opencv-matrix", "opencv-nd-matrix"):
    _Loader.add_constructor(f"tag:yaml.org,2002:{_tag}", _construct_opencv_matrix)

# OpenCV writes "%YAML:1.0" (a colon, not YAML's space): no YAML parser takes that directive.
_OPENCV_DIRECTIVE = re.compile(r"\A\s*%YAML[: ]\s*1\.\d+[^\n]*\n")


def read_camera_file(path: str | Path, camera_type: type[Camera]) -> Camera:
    """Read any camera file cableref knows (see the module docs) into a ``camera_type``
    (:meth:`Camera.from_file` passes its class); ConfigError otherwise."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such camera file")
    raw = read_input_bytes(p, "camera file")
    if raw[:2] == b"\x1f\x8b":  # OpenCV's FileStorage reads and writes ".yml.gz" and the like
        try:
            # Bounded: a small gzip file can inflate to gigabytes.
            with gzip.GzipFile(fileobj=io.BytesIO(raw)) as g:
                raw = g.read(MAX_INPUT_BYTES + 1)
        except (OSError, EOFError) as exc:
            raise ConfigError(f"{p}: a broken gzip file ({exc})") from None
    if len(raw) > MAX_INPUT_BYTES:
        raise ConfigError(f"{p}: larger than {MAX_INPUT_BYTES // 1_000_000} MB: not a camera file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file, so not a camera file") from None
    head = text.lstrip()[:200]
    suffix = p.name.lower().removesuffix(".gz").rsplit(".", 1)[-1] if "." in p.name else ""
    if suffix == "toml" or (suffix not in ("yml", "yaml", "json", "xml") and _looks_toml(head)):
        return camera_type._from_toml(p)
    if head.startswith(("<?xml", "<opencv_storage")) or suffix == "xml":
        return _camera_from_dict(p, _read_xml(p, text), OPENCV, camera_type)
    data = _parse_yaml(p, text)  # JSON is YAML too (OpenCV's JSON FileStorage included)
    return camera_from_dict(data, camera_type, str(p))


def _looks_toml(head: str) -> bool:
    return bool(re.match(r"(#[^\n]*\n\s*)*[A-Za-z_][\w-]*\s*=", head))


def _parse_yaml(p: Path, text: str) -> Any:
    body = _OPENCV_DIRECTIVE.sub("", text, count=1)
    try:
        return yaml.load(body, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except RecursionError:
        raise ConfigError(f"{p}: not valid YAML: nested too deep") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{p}: not valid YAML{where}: {problem}") from None


def _read_xml(p: Path, text: str) -> dict[str, Any]:
    """An OpenCV FileStorage XML file as plain dicts (matrices as ``{rows, cols, dt, data}``)."""
    import cv2

    # A broken XML file makes the constructor raise cv2.error, or (measured with a truncated file,
    # OpenCV 5.1) SystemError "returned a result with an exception set".
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as exc:
        why = getattr(exc, "err", None) or str(exc).strip().splitlines()[-1]
        raise ConfigError(f"{p}: not a valid OpenCV FileStorage XML file ({why})") from None
    try:
        if not fs.isOpened():
            raise ConfigError(f"{p}: not a valid OpenCV FileStorage XML file")
        root = _fs_value(fs.root())
    except cv2.error as exc:
        raise ConfigError(f"{p}: not a valid OpenCV FileStorage XML file ({exc.err})") from None
    finally:
        fs.release()
    if not isinstance(root, dict):
        raise ConfigError(f"{p}: an OpenCV XML file without named nodes, not a camera file")
    return root


def _fs_value(node: Any) -> Any:
    if node.isMap():
        return {k: _fs_value(node.getNode(k)) for k in node.keys()}
    if node.isSeq():
        return [_fs_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    return None


# ---- recognising the format ------------------------------------------------------------------


def camera_from_dict(data: Any, camera_type: type[Camera], where: str = "camera file") -> Camera:
    """A camera from a parsed YAML/JSON document, whatever the format; ConfigError naming it."""
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a YAML {type(data).__name__}, not a mapping"
        raise ConfigError(f"{where}: {kind}; {_KNOWN}")
    return _camera_from_dict(Path(where), data, detect_format(data), camera_type)


_KNOWN = (
    "cableref reads camera.toml, ROS camera_info YAML (camera_matrix, distortion_model, "
    "distortion_coefficients, image_width, image_height) and OpenCV calibration files "
    "(camera_matrix, distortion_coefficients as !!opencv-matrix)"
)


def detect_format(data: dict[str, Any]) -> str:
    """Which tool wrote this document: :data:`ROS`, :data:`ROS_MSG`, :data:`OPENCV`, or
    :data:`KALIBR`; ConfigError naming the keys found when it is none of them."""
    cams = [k for k, v in data.items() if re.fullmatch(r"cam\d+", str(k)) and isinstance(v, dict)]
    if cams and any("intrinsics" in data[k] or "camera_model" in data[k] for k in cams):
        return KALIBR
    km = _first(data, "camera_matrix", "cameraMatrix", "Camera_Matrix")
    if isinstance(km, dict):
        if km.get("type_id") == _OPENCV_MATRIX or "dt" in km:
            return OPENCV
        return ROS
    if km is not None:
        return ROS if "distortion_model" in data or "image_width" in data else OPENCV
    if _first(data, "K", "k") is not None and ("width" in data or "distortion_model" in data):
        return ROS_MSG
    keys = ", ".join(str(k) for k in list(data)[:12]) or "none"
    raise ConfigError(f"not a camera file cableref knows (top-level keys: {keys}); {_KNOWN}")


def _first(data: dict[str, Any], *names: str) -> Any:
    for n in names:
        if n in data:
            return data[n]
    return None


def _camera_from_dict(p: Path, data: dict[str, Any], fmt: str, camera_type: type[Camera]) -> Camera:
    try:
        if fmt == KALIBR:
            raise ConfigError(_kalibr_message(data))
        if fmt == ROS:
            return _from_ros(data, camera_type)
        if fmt == ROS_MSG:
            return _from_ros_message(data, camera_type)
        return _from_opencv(data, camera_type)
    except ConfigError as exc:
        msg = str(exc)
        if not msg.startswith(("this looks like", "not a camera file")):
            msg = f"{fmt}: {msg}"
        raise ConfigError(f"{p}: {msg}") from None


def _kalibr_message(data: dict[str, Any]) -> str:
    cams = sorted(k for k in data if re.fullmatch(r"cam\d+", str(k)))
    first = data[cams[0]] if cams else {}
    model = f"{first.get('camera_model', '?')}/{first.get('distortion_model', '?')}"
    return (
        f"this looks like a Kalibr camchain ({', '.join(cams)}; {model}), which is not "
        "supported; give one camera as ROS camera_info YAML or camera.toml (Kalibr's "
        "intrinsics [fu, fv, pu, pv] are fx, fy, cx, cy, and pinhole-radtan's distortion_coeffs "
        "[k1, k2, r1, r2] are OpenCV's [k1, k2, p1, p2]), or calibrate with cableref calibrate"
    )


# ---- value checks that name the key ---------------------------------------------------------


def _number(value: Any, key: str) -> float:
    # PyYAML (YAML 1.1) reads "1e-05" as a string; ROS and OpenCV both write such numbers
    if isinstance(value, bool):
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    if isinstance(value, int | float):
        v = float(value)
    elif isinstance(value, str):
        try:
            v = float(value)
        except ValueError:
            raise ConfigError(f"{key}: expected a number, got {value!r}") from None
    else:
        raise ConfigError(f"{key}: expected a number, got {type(value).__name__}")
    if not math.isfinite(v):
        raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    return v


def _numbers(value: Any, key: str) -> list[float]:
    if not isinstance(value, list):
        raise ConfigError(f"{key}: expected a list of numbers, got {type(value).__name__}")
    return [_number(v, f"{key}[{i}]") for i, v in enumerate(value)]


def _int(value: Any, key: str) -> int:
    v = _number(value, key)
    if v != int(v) or v <= 0:
        raise ConfigError(f"{key}: expected a positive whole number, got {value!r}")
    return int(v)


def _required(data: dict[str, Any], key: str) -> Any:
    if key not in data or data[key] is None:
        raise ConfigError(f"missing key {key!r}")
    return data[key]


def _matrix(value: Any, key: str, sizes: tuple[int, ...] | None = None) -> list[float]:
    """The numbers of a ``{rows, cols, data}`` matrix (ROS or OpenCV) or of a plain list."""
    if isinstance(value, dict):
        if "data" not in value:
            raise ConfigError(f"{key}: missing key 'data' (expected rows, cols, data)")
        nums = _numbers(value["data"], f"{key}.data")
        if "rows" in value or "cols" in value:
            rows = _int(value.get("rows"), f"{key}.rows")
            cols = _int(value.get("cols"), f"{key}.cols")
            if rows * cols != len(nums):
                raise ConfigError(
                    f"{key}: rows x cols is {rows}x{cols} = {rows * cols} but data has "
                    f"{len(nums)} numbers"
                )
    elif isinstance(value, list):
        nums = _numbers(sum(value, []) if value and isinstance(value[0], list) else value, key)
    else:
        raise ConfigError(f"{key}: expected a matrix (rows, cols, data), got {value!r}")
    if sizes is not None and len(nums) not in sizes:
        want = " or ".join(str(s) for s in sizes)
        raise ConfigError(f"{key}: expected {want} numbers, got {len(nums)}")
    return nums


def _camera(
    k: list[float], d: list[float], size: tuple[int, int], key_k: str, camera_type: type[Camera]
) -> Camera:
    try:
        return camera_type(np.reshape(k, (3, 3)), np.asarray(d), size)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("camera_matrix", key_k, 1)) from None


# ---- ROS -------------------------------------------------------------------------------------


def _ros_distortion(model: Any, d: list[float], key: str) -> list[float]:
    if not isinstance(model, str):
        raise ConfigError(f"distortion_model: expected a string, got {model!r}")
    if model in ("equidistant", "fisheye", "kannala_brandt"):
        raise ConfigError(
            f"distortion_model {model!r} (fisheye) is not supported: cableref's pose sensor "
            "uses OpenCV's pinhole model (plumb_bob or rational_polynomial); calibrate the "
            "camera with cableref calibrate"
        )
    if model not in ROS_MODELS:
        raise ConfigError(
            f"distortion_model {model!r} is not supported; expected one of " + ", ".join(ROS_MODELS)
        )
    n = ROS_MODELS[model]
    if model == "plumb_bob" and len(d) == 4:
        d = [*d, 0.0]  # an older writer's k1, k2, p1, p2 without k3
    if len(d) == 0:
        d = [0.0] * n
    if len(d) != n:
        raise ConfigError(f"{key}: {model} has {n} coefficients, got {len(d)}")
    return d


def _from_ros(data: dict[str, Any], camera_type: type[Camera]) -> Camera:
    w = _int(_required(data, "image_width"), "image_width")
    h = _int(_required(data, "image_height"), "image_height")
    k = _matrix(_required(data, "camera_matrix"), "camera_matrix", (9,))
    dv = data.get("distortion_coefficients")
    d = _matrix(dv, "distortion_coefficients") if dv is not None else []
    model = data.get("distortion_model", "plumb_bob")
    d = _ros_distortion(model, d, "distortion_coefficients")
    return _camera(k, d, (w, h), "camera_matrix", camera_type)


def _from_ros_message(data: dict[str, Any], camera_type: type[Camera]) -> Camera:
    kk = "K" if "K" in data else "k"
    dk = "D" if "D" in data else "d"
    w = _int(_required(data, "width"), "width")
    h = _int(_required(data, "height"), "height")
    k = _matrix(data[kk], kk, (9,))
    d = _matrix(data[dk], dk) if data.get(dk) is not None else []
    d = _ros_distortion(data.get("distortion_model", "plumb_bob"), d, dk)
    return _camera(k, d, (w, h), kk, camera_type)


# ---- OpenCV ----------------------------------------------------------------------------------


def _from_opencv(data: dict[str, Any], camera_type: type[Camera]) -> Camera:
    kk = next(n for n in ("camera_matrix", "cameraMatrix", "Camera_Matrix") if n in data)
    k = _matrix(data[kk], kk, (9,))
    dk = next(
        (n for n in ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D") if n in data),
        None,
    )
    if dk is not None and data.get("fisheye_model") not in (None, 0, False):
        # OpenCV's calibration tutorial writes fisheye_model: 1 and 4 fisheye coefficients
        raise ConfigError(
            "fisheye_model: 1 (OpenCV's fisheye model) is not supported: cableref's pose sensor "
            "uses OpenCV's pinhole model; calibrate the camera with cableref calibrate"
        )
    d = _matrix(data[dk], dk, (4, 5, 8, 12, 14)) if dk is not None else []
    if "image_width" in data or "image_height" in data:
        size = (
            _int(_required(data, "image_width"), "image_width"),
            _int(_required(data, "image_height"), "image_height"),
        )
    elif "image_size" in data or "imageSize" in data:
        sk = "image_size" if "image_size" in data else "imageSize"
        vals = _matrix(data[sk], sk, (2,))
        size = (_int(vals[0], f"{sk}[0]"), _int(vals[1], f"{sk}[1]"))
    else:
        raise ConfigError("missing key 'image_width' and 'image_height' (or 'image_size')")
    cam = _camera(k, d, size, kk, camera_type)
    rms = data.get("avg_reprojection_error")
    if rms is not None:
        cam.rms_px = _number(rms, "avg_reprojection_error")
    pv = data.get("per_view_reprojection_errors")
    if pv is not None:
        cam.per_view_rms_px = _matrix(pv, "per_view_reprojection_errors")
    cam.pattern = _opencv_pattern(data)
    return cam


def square_mm(square_size: float) -> float | None:
    """The square size of an OpenCV calibration file in mm, or None when the unit is unknown.

    OpenCV's samples write ``square_size`` in the unit the user gave: ``calibration.cpp -s 0.025``
    (metres, as its ``left_intrinsics.yml``) or the tutorial's ``Square_Size`` 50 (mm, as its
    ``in_VID5.xml``). No printed board has squares below 2 mm or above 0.5 m, so a value under
    0.5 is metres and one of 2 or more is millimetres; 0.5 to 2 (1 is calibration.cpp's
    default when ``-s`` is not given) cannot be told apart and is not recorded.
    """
    if not (square_size > 0 and math.isfinite(square_size)):
        return None
    if square_size < 0.5:
        return square_size * 1000.0
    if square_size >= 2.0:
        return square_size
    return None


def _opencv_pattern(data: dict[str, Any]) -> str | None:
    bw, bh, sq = data.get("board_width"), data.get("board_height"), data.get("square_size")
    if bw is None or bh is None or sq is None:
        return None
    cols, rows = _int(bw, "board_width"), _int(bh, "board_height")
    mm = square_mm(_number(sq, "square_size"))
    if mm is None:
        return None
    # 25.000000372529 mm is the float32 0.025 that calibration.cpp stores: round off the noise
    return f"chessboard:{cols}x{rows}:{float(f'{mm:.6g}'):g}"


# ---- writing ROS -----------------------------------------------------------------------------


def _yaml_float(v: float) -> str:
    """repr (exact round trip) in a form YAML 1.1 readers (PyYAML) take as a float, not a
    string: they need a dot in the mantissa ("1.0e-05", not "1e-05")."""
    text = repr(float(v))
    if not math.isfinite(v):
        raise ConfigError(f"cannot write a non-finite number ({v}) to a ROS camera file")
    mantissa, e, exp = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + e + exp


def _ros_matrix(key: str, rows: int, cols: int, values: Any) -> str:
    data = ", ".join(_yaml_float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1))
    return f"{key}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"


def ros_yaml_text(camera: Camera, camera_name: str = "camera") -> str:
    """The camera as ROS ``camera_info`` YAML, laid out as ``camera_calibration`` writes it.

    The projection matrix is OpenCV's optimal new camera matrix at alpha 0, as
    ``camera_calibration`` computes it for a monocular camera. Models with 12 or 14 coefficients
    (thin prism, tilted sensor) have no ROS name and are refused.
    """
    import cv2

    d = np.asarray(camera.dist_coeffs, dtype=np.float64).reshape(-1)
    if d.size == 4:
        d = np.r_[d, 0.0]
    if d.size == 5:
        model = "plumb_bob"
    elif d.size == 8:
        model = "rational_polynomial"
    else:
        raise ConfigError(
            f"dist_coeffs: ROS camera_info has no model with {d.size} coefficients (plumb_bob "
            "has 5, rational_polynomial 8); write camera.toml instead"
        )
    if not re.fullmatch(r"[A-Za-z0-9_./-]+", camera_name):
        raise ConfigError(f"camera_name: {camera_name!r} is not a plain name")
    w, h = camera.image_size
    try:
        p3, _ = cv2.getOptimalNewCameraMatrix(camera.camera_matrix, d, (w, h), 0.0)
    except cv2.error as exc:
        raise ConfigError(f"camera: cannot compute the projection matrix ({exc.err})") from None
    proj = np.zeros((3, 4))
    proj[:, :3] = p3
    note = ""
    if camera.rms_px is not None:
        note += f"# cableref calibration: RMS {camera.rms_px:.4f} px"
        note += f" over {len(camera.per_view_rms_px)} views" if camera.per_view_rms_px else ""
        note += f", pattern {camera.pattern}\n" if camera.pattern else "\n"
    return (
        note
        + f"image_width: {w}\nimage_height: {h}\ncamera_name: {camera_name}\n"
        + _ros_matrix("camera_matrix", 3, 3, camera.camera_matrix)
        + f"distortion_model: {model}\n"
        + _ros_matrix("distortion_coefficients", 1, d.size, d)
        + _ros_matrix("rectification_matrix", 3, 3, np.eye(3))
        + _ros_matrix("projection_matrix", 3, 4, proj)
    )


def written_format(path: str | Path) -> str:
    """The format :func:`write_camera_file` writes for ``path`` (by its suffix), or a
    ``ConfigError`` naming the suffix it does not write: checked before a calibration's capture."""
    suffix = Path(path).suffix.lower()
    if suffix in (".yaml", ".yml"):
        return ROS
    if suffix in (".toml", ""):
        return "camera.toml"
    raise ConfigError(
        f"{path}: unknown camera file type {Path(path).suffix!r}; write .toml (cableref) or "
        ".yaml (ROS camera_info)"
    )


def write_camera_file(camera: Camera, path: str | Path) -> str:
    """Write ``camera.toml`` or, for ``.yaml`` / ``.yml``, ROS camera_info; returns the format."""
    p = Path(path)
    fmt = written_format(p)
    if fmt == ROS:
        directory = p.parent if str(p.parent) else Path(".")
        if not directory.is_dir():
            raise ConfigError(f"{p}: folder {directory} does not exist")
        atomic_write_text(p, ros_yaml_text(camera))
        return ROS
    camera.to_toml(p)
    return "camera.toml"
