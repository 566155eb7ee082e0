"""ROS camera files, in every form ROS writes one, read into a :class:`Camera` and written.

- **camera_info YAML**, as ``camera_calibration`` (``ost.yaml``) and ``camera_calibration_parsers``
  write it (``image_width``, ``camera_name``, ``camera_matrix: {rows, cols, data}``,
  ``distortion_model``, ``distortion_coefficients``, ``rectification_matrix``,
  ``projection_matrix``; ROS 1's also ``calibration_time``, ``binning_x``, ``roi``...).
- **camera_info INI** (the "Videre" format of ``camera_calibration_parsers``, and the ``ost.txt``
  of ``camera_calibration``): an ``[image]`` section with ``width`` and ``height``, each key on a
  line of its own and its numbers on the lines below; a camera section named after the camera
  (``[narrow_stereo]``, ``[mono_left]``) with ``camera matrix`` (3 rows), ``distortion`` (one
  row of 5 or 8), ``rectification`` (3 rows) and ``projection`` (3 rows of 4); an optional
  ``[externals]`` section, which ROS ignores too. Lines starting with ``#`` or ``;`` are comments.
  The number of distortion coefficients says the model (5 plumb_bob, 8 rational_polynomial), as
  in ROS's reader.
- **a CameraInfo message** as ``rostopic echo`` (ROS 1: ``header: {seq, stamp: {secs, nsecs}}``,
  ``D K R P``) or ``ros2 topic echo`` (``d k r p``, block or ``--flow-style`` lists) print it, each
  message followed by a ``---`` line; several messages in one dump must agree on the camera.
  A service request's ``camera_info:`` (``SetCameraInfo``) is read too.
- **a CameraInfo message as CSV**: ``rostopic echo -p`` (a ``%time,field.header.seq,...`` header
  naming ``field.width``, ``field.D0``..., ``field.K0``...) and ``ros2 topic echo --csv`` (no
  header: the values in the message's order, 43 of them and the distortion coefficients).

Written: YAML (:func:`ros_yaml_text`) and INI (:func:`ros_ini_text`), under a ``camera_name``
that ROS's ``camera_info_manager`` accepts (letters, digits, ``_``): the driver loading the file
warns "[NAME] does not match OTHER in file ..." unless it is the driver's camera name.

Refused by name: the fisheye (``equidistant``) model, distortion models cableref's pinhole pose
sensor does not have (with a word on RealSense's and an empty model), a stereo ``ost.txt`` (two
cameras), a message printed without its arrays (``--no-arr``), messages of different cameras,
and ROS's recordings and archives (a ROS 1 bag, a ROS 2 bag in SQLite or MCAP, camera_calibration's
``calibrationdata.tar.gz``), each with the command that gets the camera file out of it.
"""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING, Any

import numpy as np

from cableref.base.errors import ConfigError
from cableref.vision.camera_values import build_camera, matrix, number, required, whole

if TYPE_CHECKING:  # the model imports the readers; they build its class
    from cableref.vision.camera_model import Camera

ROS = "ROS camera_info YAML"
ROS_MSG = "ROS CameraInfo message"
ROS_INI = "ROS camera_info INI"

#: ROS distortion models and the number of coefficients cableref takes from each (OpenCV order).
ROS_MODELS = {"plumb_bob": 5, "rational_polynomial": 8}

#: What ROS's camera_info_manager accepts as a camera name (``setCameraName``).
CAMERA_NAME = re.compile(r"[A-Za-z0-9_]+")


def check_camera_name(name: str) -> str:
    """``name`` if ROS's camera_info_manager accepts it (letters, digits and ``_``), else a
    ConfigError naming the rule."""
    if not isinstance(name, str) or not CAMERA_NAME.fullmatch(name):
        raise ConfigError(
            f"camera_name: {name!r} is not a ROS camera name (letters, digits and _ only, as "
            "camera_info_manager requires; give the name the camera's driver uses, or it warns "
            "'does not match' when it loads the file)"
        )
    return name


# ---- files that hold a camera but are not camera files ------------------------------------------

_BAG_1 = "rostopic echo -b FILE -n 1 /CAMERA/camera_info > camera.yaml"
_BAG_2 = "ros2 bag play FILE, then ros2 topic echo --once /CAMERA/camera_info > camera.yaml"
_TAR = "tar -xzf FILE ost.yaml (ost.txt and left.yaml, right.yaml for a stereo pair)"


def not_a_camera_file(name: str, head: bytes) -> str | None:
    """What a ROS recording or archive is, and how to get its camera out, from its name or its
    first bytes (a bag is refused before it is read: they are large); None for anything else."""
    low = name.lower()
    if low.endswith(".bag") or head.startswith(b"#ROSBAG V"):
        return f"a ROS 1 bag, not a camera file; print its CameraInfo with {_BAG_1}"
    if low.endswith((".db3", ".mcap")) or head.startswith((b"SQLite format 3\0", b"\x89MCAP")):
        return f"a ROS 2 bag, not a camera file; print its CameraInfo with {_BAG_2}"
    if low.endswith((".tar.gz", ".tgz", ".tar")) or head[257:262] == b"ustar":
        return f"an archive (camera_calibration's calibrationdata.tar.gz?); extract it: {_TAR}"
    return None


# ---- the distortion model ------------------------------------------------------------------------


def ros_distortion(model: Any, d: list[float], key: str) -> list[float]:
    """The coefficients of ROS's ``model`` in OpenCV's order; ConfigError for other models."""
    if not isinstance(model, str):
        raise ConfigError(f"distortion_model: expected a string, got {model!r}")
    if model in ("equidistant", "fisheye", "kannala_brandt"):
        raise ConfigError(
            f"distortion_model {model!r} (fisheye) is not supported: cableref's pose sensor "
            "uses OpenCV's pinhole model (plumb_bob or rational_polynomial); calibrate the "
            "camera with cableref calibrate"
        )
    if model == "":
        raise ConfigError(
            "distortion_model is empty: the publisher did not say how its lens distorts (ROS "
            "itself treats that as unknown); if the camera has no distortion (a simulator's), "
            "say distortion_model: plumb_bob with five zeros"
        )
    if model not in ROS_MODELS:
        hint = (
            " (a librealsense model name, as a RealSense bag records it)"
            if "conrady" in model.lower()
            else ""
        )
        raise ConfigError(
            f"distortion_model {model!r}{hint} is not supported; expected one of "
            + ", ".join(ROS_MODELS)
        )
    n = ROS_MODELS[model]
    if model == "plumb_bob" and len(d) == 4:
        d = [*d, 0.0]  # an older writer's k1, k2, p1, p2 without k3
    if len(d) == 0:
        d = [0.0] * n
    if len(d) != n:
        raise ConfigError(f"{key}: {model} has {n} coefficients, got {len(d)}")
    return d


def _model_of(n: int, key: str) -> str:
    for model, count in ROS_MODELS.items():
        if n == count:
            return model
    raise ConfigError(
        f"{key}: {n} coefficients; ROS's INI format has 5 (plumb_bob) or 8 (rational_polynomial)"
    )


# ---- YAML and messages ---------------------------------------------------------------------------


def from_ros_yaml(data: dict[str, Any], camera_type: type[Camera]) -> Camera:
    w = whole(required(data, "image_width"), "image_width")
    h = whole(required(data, "image_height"), "image_height")
    k = matrix(required(data, "camera_matrix"), "camera_matrix", (9,))
    dv = data.get("distortion_coefficients")
    d = matrix(dv, "distortion_coefficients") if dv is not None else []
    model = data.get("distortion_model", "plumb_bob")
    d = ros_distortion(model, d, "distortion_coefficients")
    for key, size in (("rectification_matrix", 9), ("projection_matrix", 12)):
        if data.get(key) is not None:
            matrix(data[key], key, (size,))
    return build_camera(k, d, (w, h), "camera_matrix", camera_type)


def is_message(data: dict[str, Any]) -> bool:
    """A CameraInfo message (either ROS's spelling), or a service request holding one."""
    if isinstance(data.get("camera_info"), dict) and len(data) == 1:
        data = data["camera_info"]
    has_k = "K" in data or "k" in data
    return has_k and ("width" in data or "distortion_model" in data)


def _array(data: dict[str, Any], key: str, sizes: tuple[int, ...] | None) -> list[float]:
    value = data[key]
    if isinstance(value, str) and value.startswith("<"):
        raise ConfigError(
            f"{key}: {value!r}: the message was printed without its arrays (--no-arr, "
            "--noarr); echo it again without that option"
        )
    return matrix(value, key, sizes)


def from_ros_message(data: dict[str, Any], camera_type: type[Camera]) -> Camera:
    if isinstance(data.get("camera_info"), dict) and len(data) == 1:
        data = data["camera_info"]  # a SetCameraInfo request
    kk = "K" if "K" in data else "k"
    dk = "D" if "D" in data else "d"
    w = whole(required(data, "width"), "width")
    h = whole(required(data, "height"), "height")
    k = _array(data, kk, (9,))
    d = _array(data, dk, None) if data.get(dk) is not None else []
    d = ros_distortion(data.get("distortion_model", "plumb_bob"), d, dk)
    return build_camera(k, d, (w, h), kk, camera_type)


def one_message(docs: list[Any]) -> Any:
    """The document of a YAML stream: the only one, or the first of several CameraInfo messages
    (a ``rostopic echo`` dump, ``---`` between them) when they all describe the same camera."""
    docs = [d for d in docs if d is not None]
    if len(docs) <= 1:
        return docs[0] if docs else None
    if not all(isinstance(d, dict) and is_message(d) for d in docs):
        raise ConfigError(
            f"{len(docs)} YAML documents ('---' between them), not all of them CameraInfo "
            "messages; give one camera file"
        )

    def camera_of(d: dict[str, Any]) -> tuple[Any, ...]:
        d = d.get("camera_info", d) if len(d) == 1 else d
        keys = ("width", "height", "distortion_model", "K", "k", "D", "d")
        return tuple(repr(d.get(key)) for key in keys)

    first = camera_of(docs[0])
    for i, d in enumerate(docs[1:], start=2):
        if camera_of(d) != first:
            raise ConfigError(
                f"{ROS_MSG}: message {i} of {len(docs)} describes another camera than message 1 "
                "(width, height, distortion or K differ); keep the one meant"
            )
    return docs[0]


# ---- CSV: rostopic echo -p, ros2 topic echo --csv ------------------------------------------------

ROS_CSV = "ROS CameraInfo CSV"
#: The columns of ``ros2 topic echo --csv`` besides the distortion coefficients: the stamp (2),
#: frame_id, height, width, distortion_model, then k r p (30), binning (2) and roi (5).
_ROS2_FIXED = 43


def looks_csv(text: str) -> bool:
    """``rostopic echo -p`` (a ``%time,field.…`` header) or ``ros2 topic echo --csv`` (rows of
    43 + len(d) values, no header) of a CameraInfo."""
    first = next((s.strip() for s in text.splitlines() if s.strip()), "")
    if first.startswith("%time,field."):
        return True
    cells = first.split(",")
    return len(cells) >= _ROS2_FIXED and all(cells[i].isdigit() for i in (0, 1, 3, 4))


def _csv_rows(text: str) -> list[list[str]]:
    import csv
    import io

    return [row for row in csv.reader(io.StringIO(text)) if row]


def from_ros_csv(text: str, camera_type: type[Camera]) -> Camera:
    """The camera of a CSV dump; its rows (messages) must all describe the same camera."""
    rows = _csv_rows(text)
    if not rows:
        raise ConfigError("empty")
    # each message: width, height, distortion_model, D, K (as text)
    messages: list[tuple[str, str, str, tuple[str, ...], tuple[str, ...]]] = []
    if rows[0][0] == "%time":  # ROS 1: named columns
        head = rows[0]

        def cols(prefix: str) -> list[int]:
            found = [(int(h[len(prefix) :]), i) for i, h in enumerate(head)
                     if re.fullmatch(re.escape(prefix) + r"\d+", h)]  # fmt: skip
            return [i for _, i in sorted(found)]

        named = {}
        for key in ("width", "height", "distortion_model"):
            if f"field.{key}" not in head:
                raise ConfigError(f"rostopic echo -p: no column field.{key}")
            named[key] = head.index(f"field.{key}")
        ik, idd = cols("field.K"), cols("field.D")
        for n, row in enumerate(rows[1:], start=2):
            if len(row) != len(head):
                raise ConfigError(f"row {n}: {len(row)} values under {len(head)} columns")
            w, h, model = (row[named[k]] for k in ("width", "height", "distortion_model"))
            messages.append((w, h, model, tuple(row[i] for i in idd), tuple(row[i] for i in ik)))
    else:  # ROS 2: positional
        for n, row in enumerate(rows, start=1):
            nd = len(row) - _ROS2_FIXED
            if nd < 0:
                raise ConfigError(f"row {n}: {len(row)} values, a CameraInfo has {_ROS2_FIXED}+")
            messages.append((row[4], row[3], row[5], tuple(row[6 : 6 + nd]),
                             tuple(row[6 + nd : 15 + nd])))  # fmt: skip
    if not messages:
        raise ConfigError("a header without any message")
    if len(set(messages)) > 1:
        raise ConfigError(f"{len(messages)} messages of different cameras; keep the one meant")
    w, h, model, d_text, k_text = messages[0]
    d = [number(v, f"D[{i}]") for i, v in enumerate(d_text)]
    k = [number(v, f"K[{i}]") for i, v in enumerate(k_text)]
    if len(k) != 9:
        raise ConfigError(f"K: expected 9 numbers, got {len(k)}")
    d = ros_distortion(model, d, "D")
    return build_camera(k, d, (whole(w, "width"), whole(h, "height")), "K", camera_type)


# ---- INI -----------------------------------------------------------------------------------------

_INI_KEYS = {
    "image": ("width", "height"),
    "externals": ("translation", "rotation"),
    "camera": ("camera matrix", "distortion", "rectification", "projection"),
}
_ALL_INI_KEYS = {k for keys in _INI_KEYS.values() for k in keys}


def looks_ini(text: str) -> bool:
    """The first line that is not blank or a comment is ROS's ``[image]`` section."""
    for line in text.splitlines():
        s = line.strip()
        if s and not s.startswith(("#", ";")):
            return s.lower() == "[image]"
    return False


def _ini_sections(text: str) -> list[tuple[str, dict[str, list[str]]]]:
    """The sections in file order: (name, {key: its number tokens})."""
    sections: list[tuple[str, dict[str, list[str]]]] = []
    key: str | None = None
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.split("#", 1)[0].strip()  # ROS 1's reader skips '#' comments anywhere
        if not s or s.startswith(";"):
            continue
        if s.startswith("[") and s.endswith("]"):
            sections.append((s[1:-1].strip(), {}))
            key = None
        elif not sections:
            raise ConfigError(f"line {n}: {s[:40]!r} before the first section ([image])")
        elif s.lower() in _ALL_INI_KEYS:
            key = s.lower()
            sections[-1][1][key] = []
        elif key is None:
            raise ConfigError(f"line {n}: {s[:40]!r} in [{sections[-1][0]}] is no key of ROS's")
        else:
            sections[-1][1][key].append(s)
    return sections


def _ini_rows(rows: list[str], key: str, shape: tuple[int, int], where: str) -> list[float]:
    """A matrix of ``shape``, one row per line as ROS's readers take it."""
    r, c = shape
    if len(rows) != r:
        raise ConfigError(f"[{where}] {key}: expected {r} line(s) of {c} numbers, got {len(rows)}")
    out: list[float] = []
    for i, row in enumerate(rows):
        tokens = row.split()
        if len(tokens) != c and not (r == 1 and key == "distortion"):
            raise ConfigError(f"[{where}] {key}: line {i + 1} has {len(tokens)} numbers, not {c}")
        out += [number(t, f"[{where}] {key}") for t in tokens]
    return out


def from_ros_ini(text: str, camera_type: type[Camera]) -> tuple[Camera, str]:
    """The camera of a ROS INI file and its camera name (the camera section's)."""
    sections = _ini_sections(text)
    cams = [(name, keys) for name, keys in sections if name.lower() not in ("image", "externals")]
    images = [keys for name, keys in sections if name.lower() == "image"]
    if len(cams) > 1:
        names = ", ".join(f"[{name}]" for name, _ in cams)
        raise ConfigError(
            f"{len(cams)} cameras ({names}): a stereo calibration (camera_calibration's ost.txt "
            "of a stereo pair); cableref takes one camera: keep one camera's [image] and camera "
            "sections in a file of its own"
        )
    if not images:
        raise ConfigError("missing section [image] (width, height)")
    if not cams:
        raise ConfigError("missing the camera section ([narrow_stereo] or the camera's name)")
    image, (name, cam) = images[0], cams[0]
    size = []
    for key in ("width", "height"):
        if key not in image:
            raise ConfigError(f"[image]: missing key {key!r}")
        size.append(whole(" ".join(image[key]) or None, f"[image] {key}"))
    for key in _INI_KEYS["camera"]:
        if key not in cam:
            raise ConfigError(f"[{name}]: missing key {key!r}")
    k = _ini_rows(cam["camera matrix"], "camera matrix", (3, 3), name)
    d = _ini_rows(cam["distortion"], "distortion", (1, 8), name)
    d = ros_distortion(_model_of(len(d), f"[{name}] distortion"), d, f"[{name}] distortion")
    _ini_rows(cam["rectification"], "rectification", (3, 3), name)
    _ini_rows(cam["projection"], "projection", (3, 4), name)
    camera = build_camera(k, d, (size[0], size[1]), f"[{name}] camera matrix", camera_type)
    return camera, name


# ---- writing -------------------------------------------------------------------------------------


def _yaml_float(v: float) -> str:
    """repr (exact round trip) in a form YAML 1.1 readers (PyYAML) take as a float, not a
    string: they need a dot in the mantissa ("1.0e-05", not "1e-05")."""
    if not math.isfinite(v):
        raise ConfigError(f"cannot write a non-finite number ({v}) to a ROS camera file")
    mantissa, e, exp = repr(float(v)).partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + e + exp


def _ros_parts(camera: Camera) -> tuple[str, Any, Any]:
    """The ROS model, its coefficients and the 3 x 4 projection matrix (OpenCV's optimal new
    camera matrix at alpha 0, as ``camera_calibration`` computes it for a monocular camera)."""
    import cv2

    d = np.asarray(camera.dist_coeffs, dtype=np.float64).reshape(-1)
    if d.size == 4:
        d = np.r_[d, 0.0]
    if d.size not in (5, 8):
        raise ConfigError(
            f"dist_coeffs: ROS camera_info has no model with {d.size} coefficients (plumb_bob "
            "has 5, rational_polynomial 8); write camera.toml instead"
        )
    model = "plumb_bob" if d.size == 5 else "rational_polynomial"
    try:
        p3, _ = cv2.getOptimalNewCameraMatrix(camera.camera_matrix, d, camera.image_size, 0.0)
    except cv2.error as exc:
        raise ConfigError(f"camera: cannot compute the projection matrix ({exc.err})") from None
    proj = np.zeros((3, 4))
    proj[:, :3] = p3
    return model, d, proj


def _note(camera: Camera) -> str:
    if camera.rms_px is None:
        return ""
    note = f"# cableref calibration: RMS {camera.rms_px:.4f} px"
    note += f" over {len(camera.per_view_rms_px)} views" if camera.per_view_rms_px else ""
    return note + (f", pattern {camera.pattern}\n" if camera.pattern else "\n")


def _ros_matrix(key: str, rows: int, cols: int, values: Any) -> str:
    data = ", ".join(_yaml_float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1))
    return f"{key}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"


def ros_yaml_text(camera: Camera, camera_name: str = "camera") -> str:
    """The camera as ROS ``camera_info`` YAML, laid out as ``camera_calibration`` writes it.
    Models with 12 or 14 coefficients (thin prism, tilted sensor) have no ROS name: refused."""
    check_camera_name(camera_name)
    model, d, proj = _ros_parts(camera)
    w, h = camera.image_size
    return (
        _note(camera)
        + f"image_width: {w}\nimage_height: {h}\ncamera_name: {camera_name}\n"
        + _ros_matrix("camera_matrix", 3, 3, camera.camera_matrix)
        + f"distortion_model: {model}\n"
        + _ros_matrix("distortion_coefficients", 1, d.size, d)
        + _ros_matrix("rectification_matrix", 3, 3, np.eye(3))
        + _ros_matrix("projection_matrix", 3, 4, proj)
    )


def _ini_matrix(key: str, values: Any) -> str:
    rows = np.atleast_2d(np.asarray(values, dtype=np.float64))
    lines = "\n".join(" ".join(repr(float(v)) for v in row) for row in rows)
    return f"{key}\n{lines}\n\n"


def ros_ini_text(camera: Camera, camera_name: str = "camera") -> str:
    """The camera as ROS's INI file, laid out as ``camera_calibration_parsers`` writes it (one
    key a line, one matrix row a line, the numbers at full precision). ROS's INI writer takes
    only plumb_bob; its readers (and ``camera_calibration``'s ``ost.txt``) take 8 coefficients
    as rational_polynomial, so both are written."""
    check_camera_name(camera_name)
    _, d, proj = _ros_parts(camera)
    w, h = camera.image_size
    return (
        _note(camera)
        + f"# Camera intrinsics\n\n[image]\n\nwidth\n{w}\n\nheight\n{h}\n\n[{camera_name}]\n\n"
        + _ini_matrix("camera matrix", camera.camera_matrix)
        + _ini_matrix("distortion", d.reshape(1, -1))
        + _ini_matrix("rectification", np.eye(3))
        + _ini_matrix("projection", proj)
    )
