"""Camera files written by other tools, read into a :class:`~cableref.vision.Camera`.

Read:

- ``camera.toml`` (cableref's own; :mod:`cableref.vision.camera_model`);
- ROS camera files in every form ROS writes (:mod:`cableref.vision.camera_ros`): ``camera_info``
  YAML, the INI format of ``camera_calibration_parsers`` (and ``camera_calibration``'s
  ``ost.txt``), and a ``CameraInfo`` message as ``rostopic echo`` / ``ros2 topic echo`` print it,
  models ``plumb_bob`` and ``rational_polynomial``;
- OpenCV FileStorage files (YAML, XML, JSON, gzipped) with ``camera_matrix`` and
  ``distortion_coefficients``, such as those of OpenCV's calibration sample and tutorial.

Written (:func:`write_camera_file`, by the file's suffix): ``camera.toml``, ROS ``camera_info``
YAML (``.yaml``, ``.yml``) and ROS INI (``.ini``), the ROS ones under a ``camera_name``. Any other
suffix is refused by its name before anything is computed (:func:`check_camera_output`).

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

import yaml

from cableref.base.errors import ConfigError
from cableref.base.files import MAX_INPUT_BYTES, atomic_write_text, read_input_bytes
from cableref.vision.camera_ros import (
    ROS,
    ROS_CSV,
    ROS_INI,
    ROS_MODELS,
    ROS_MSG,
    check_camera_name,
    from_ros_csv,
    from_ros_ini,
    from_ros_message,
    from_ros_yaml,
    is_message,
    looks_csv,
    looks_ini,
    not_a_camera_file,
    one_message,
    ros_ini_text,
    ros_yaml_text,
)
from cableref.vision.camera_values import build_camera, matrix, number, required, whole

if TYPE_CHECKING:  # the model imports this module to read its files; this one builds its class
    from cableref.vision.camera_model import Camera

OPENCV = "OpenCV calibration file"
KALIBR = "Kalibr camchain"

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
    what = not_a_camera_file(p.name, b"")
    if what is not None:  # a bag is gigabytes: refused by its name before it is read
        raise ConfigError(f"{p}: {what}")
    raw = read_input_bytes(p, "camera file")
    if raw[:2] == b"\x1f\x8b":  # OpenCV's FileStorage reads and writes ".yml.gz" and the like
        try:
            # Bounded: a small gzip file can inflate to gigabytes.
            with gzip.GzipFile(fileobj=io.BytesIO(raw)) as g:
                raw = g.read(MAX_INPUT_BYTES + 1)
        except (OSError, EOFError) as exc:
            raise ConfigError(f"{p}: a broken gzip file ({exc})") from None
    what = not_a_camera_file(p.name, raw[:512])
    if what is not None:
        raise ConfigError(f"{p}: {what}")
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
    if suffix == "csv" or looks_csv(text):  # rostopic echo -p, ros2 topic echo --csv
        try:
            return from_ros_csv(text, camera_type)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {ROS_CSV}: {exc}") from None
    if suffix == "ini" or looks_ini(text):  # ROS's INI, camera_calibration's ost.txt
        try:
            return from_ros_ini(text, camera_type)[0]
        except ConfigError as exc:
            raise ConfigError(f"{p}: {ROS_INI}: {exc}") from None
    data = _parse_yaml(p, text)  # JSON is YAML too (OpenCV's JSON FileStorage included)
    return camera_from_dict(data, camera_type, str(p))


def _looks_toml(head: str) -> bool:
    return bool(re.match(r"(#[^\n]*\n\s*)*[A-Za-z_][\w-]*\s*=", head))


def _parse_yaml(p: Path, text: str) -> Any:
    body = _OPENCV_DIRECTIVE.sub("", text, count=1)
    try:
        # a rostopic echo dump has a '---' line after each message: several documents
        docs = list(yaml.load_all(body, Loader=_Loader))  # noqa: S506 - a SafeLoader subclass
    except RecursionError:
        raise ConfigError(f"{p}: not valid YAML: nested too deep") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{p}: not valid YAML{where}: {problem}") from None
    try:
        return one_message(docs)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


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
    "distortion_coefficients, image_width, image_height), ROS INI ([image], [camera name]), "
    "a CameraInfo message as rostopic echo prints it, and OpenCV calibration files "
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
    if is_message(data):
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
            return from_ros_yaml(data, camera_type)
        if fmt == ROS_MSG:
            return from_ros_message(data, camera_type)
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


# ---- OpenCV ----------------------------------------------------------------------------------


def _from_opencv(data: dict[str, Any], camera_type: type[Camera]) -> Camera:
    kk = next(n for n in ("camera_matrix", "cameraMatrix", "Camera_Matrix") if n in data)
    k = matrix(data[kk], kk, (9,))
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
    d = matrix(data[dk], dk, (4, 5, 8, 12, 14)) if dk is not None else []
    if "image_width" in data or "image_height" in data:
        size = (
            whole(required(data, "image_width"), "image_width"),
            whole(required(data, "image_height"), "image_height"),
        )
    elif "image_size" in data or "imageSize" in data:
        sk = "image_size" if "image_size" in data else "imageSize"
        vals = matrix(data[sk], sk, (2,))
        size = (whole(vals[0], f"{sk}[0]"), whole(vals[1], f"{sk}[1]"))
    else:
        raise ConfigError("missing key 'image_width' and 'image_height' (or 'image_size')")
    cam = build_camera(k, d, size, kk, camera_type)
    rms = data.get("avg_reprojection_error")
    if rms is not None:
        cam.rms_px = number(rms, "avg_reprojection_error")
    pv = data.get("per_view_reprojection_errors")
    if pv is not None:
        cam.per_view_rms_px = matrix(pv, "per_view_reprojection_errors")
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
    cols, rows = whole(bw, "board_width"), whole(bh, "board_height")
    mm = square_mm(number(sq, "square_size"))
    if mm is None:
        return None
    # 25.000000372529 mm is the float32 0.025 that calibration.cpp stores: round off the noise
    return f"chessboard:{cols}x{rows}:{float(f'{mm:.6g}'):g}"


#: What :func:`write_camera_file` writes, by suffix.
WRITTEN = {".toml": "camera.toml", "": "camera.toml", ".yaml": ROS, ".yml": ROS, ".ini": ROS_INI}


def check_camera_output(path: str | Path, camera_name: str = "camera") -> str:
    """The format :func:`write_camera_file` writes to ``path``, or a ConfigError naming what is
    wrong (the suffix, the folder, the camera name): checked before a calibration, not after."""
    p = Path(path)
    fmt = WRITTEN.get(p.suffix.lower())
    if fmt is None:
        read = (
            " (cableref reads it, but does not write it)"
            if p.suffix.lower() in (".xml", ".json", ".txt", ".gz", ".csv")
            else ""
        )
        raise ConfigError(
            f"{p}: unknown camera file type {p.suffix!r} to write{read}; write .toml "
            "(cableref), .yaml (ROS camera_info) or .ini (ROS's INI format)"
        )
    directory = p.parent if str(p.parent) else Path(".")
    if not directory.is_dir():
        raise ConfigError(f"{p}: folder {directory} does not exist")
    if fmt != "camera.toml":
        check_camera_name(camera_name)
    return fmt


def written_format(path: str | Path, camera_name: str = "camera") -> str:
    """The format :func:`write_camera_file` writes for ``path`` (:func:`check_camera_output`)."""
    return check_camera_output(path, camera_name)


def write_camera_file(camera: Camera, path: str | Path, camera_name: str = "camera") -> str:
    """Write ``camera.toml``, ROS camera_info YAML (``.yaml``, ``.yml``) or ROS INI (``.ini``)
    by the suffix of ``path``, the ROS ones under ``camera_name``; returns the format."""
    p = Path(path)
    fmt = check_camera_output(p, camera_name)
    if fmt == ROS:
        atomic_write_text(p, ros_yaml_text(camera, camera_name))
    elif fmt == ROS_INI:
        atomic_write_text(p, ros_ini_text(camera, camera_name))
    else:
        camera.to_toml(p)
    return fmt


__all__ = [
    "KALIBR",
    "OPENCV",
    "ROS",
    "ROS_CSV",
    "ROS_INI",
    "ROS_MODELS",
    "ROS_MSG",
    "camera_from_dict",
    "check_camera_output",
    "detect_format",
    "read_camera_file",
    "ros_ini_text",
    "ros_yaml_text",
    "square_mm",
    "write_camera_file",
    "written_format",
]
