"""The pinhole camera model with OpenCV distortion, and its files.

``camera.toml`` (written by ``cableref calibrate``; ``-o camera.yaml`` writes ROS camera_info)::

    image_size = [640, 480]                 # [w, h] px
    camera_matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    dist_coeffs = [k1, k2, p1, p2, k3]
    rms_px = 0.41
    per_view_rms_px = [...]
    pattern = "chessboard:9x6:25"

:meth:`Camera.from_file` reads that, ROS camera_info YAML and OpenCV FileStorage files (YAML,
XML, JSON) such as the ``left_intrinsics.yml`` of OpenCV's calibration sample
(:mod:`cableref.vision.camera_files`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cableref.base.errors import ConfigError, VisionError
from cableref.base.files import atomic_write_text, loads_toml, read_input_text
from cableref.vision import camera_files


def _matrix(value: ArrayLike, what: str, shape: tuple[int, int]) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{what}: not a numeric array") from None
    if arr.size != shape[0] * shape[1]:
        raise ConfigError(f"{what}: expected {shape[0]}x{shape[1]} numbers, got shape {arr.shape}")
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what}: values must be finite")
    return arr


@dataclass
class Camera:
    """Intrinsics: ``camera_matrix`` (3 x 3, px), ``dist_coeffs`` (OpenCV order), ``image_size``
    ``(w, h)`` px. ``rms_px``, ``per_view_rms_px`` and ``pattern`` record the calibration."""

    camera_matrix: NDArray[np.float64]
    dist_coeffs: NDArray[np.float64]
    image_size: tuple[int, int]
    rms_px: float | None = None
    per_view_rms_px: list[float] = field(default_factory=list)
    pattern: str | None = None
    views: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.camera_matrix = _matrix(self.camera_matrix, "camera_matrix", (3, 3))
        k = self.camera_matrix
        if not (k[0, 0] > 0 and k[1, 1] > 0) or not np.allclose(k[2], [0, 0, 1]):
            raise ConfigError(
                "camera_matrix: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
            )
        try:
            d = np.asarray(
                self.dist_coeffs if self.dist_coeffs is not None else [], dtype=np.float64
            ).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError("dist_coeffs: not a list of numbers") from None
        if d.size == 0:
            d = np.zeros(5)
        if d.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
            raise ConfigError(
                f"dist_coeffs: expected 4, 5, 8, 12 or 14 finite numbers, got {d.size}"
            )
        self.dist_coeffs = d
        try:
            w, h = (int(v) for v in self.image_size)
        except (TypeError, ValueError):
            raise ConfigError(f"image_size: expected [w, h], got {self.image_size!r}") from None
        if w <= 0 or h <= 0:
            raise ConfigError(f"image_size: expected positive [w, h], got [{w}, {h}]")
        self.image_size = (w, h)

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.camera_matrix[1, 2])

    def check_image(self, image: NDArray[Any], what: str = "image") -> None:
        """Raise a VisionError unless ``image`` has this camera's size."""
        h, w = image.shape[:2]
        self.check_size(int(w), int(h), what)

    def check_size(self, w: int, h: int, what: str = "image") -> None:
        """Raise a VisionError unless ``w`` x ``h`` px is this camera's size."""
        if (w, h) != self.image_size:
            raise VisionError(
                f"{what}: image is {w}x{h} px but the camera was calibrated at "
                f"{self.image_size[0]}x{self.image_size[1]} px"
            )

    def project(self, points_c: NDArray[Any]) -> NDArray[np.float64]:
        """Project points given in the camera frame, ``(N, 3)`` m, to pixels ``(N, 2)``."""
        pts = np.asarray(points_c, dtype=np.float64).reshape(-1, 3)
        img, _ = cv2.projectPoints(
            pts, np.zeros(3), np.zeros(3), self.camera_matrix, self.dist_coeffs
        )
        return np.asarray(img, dtype=np.float64).reshape(-1, 2)

    # ---- files ------------------------------------------------------------------------------

    @classmethod
    def from_file(cls, path: str | Path) -> Camera:
        """Read ``camera.toml``, ROS camera_info YAML or an OpenCV calibration file (YAML, XML,
        JSON, optionally gzipped); see :mod:`cableref.vision.camera_files`."""
        return camera_files.read_camera_file(path, cls)

    @classmethod
    def _from_toml(cls, p: Path) -> Camera:
        data = loads_toml(read_input_text(p, "camera file"), f"{p}: not a valid camera file")
        for key in ("camera_matrix", "image_size"):
            if key not in data:
                raise ConfigError(f"{p}: missing key {key!r}")
        rms = data.get("rms_px")
        if rms is not None and (isinstance(rms, bool) or not isinstance(rms, int | float)):
            raise ConfigError(f"{p}: rms_px: expected a number, got {rms!r}")
        per_view = data.get("per_view_rms_px", [])
        if not isinstance(per_view, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in per_view
        ):
            raise ConfigError(f"{p}: per_view_rms_px: expected a list of numbers")
        pattern = data.get("pattern")
        if pattern is not None and not isinstance(pattern, str):
            raise ConfigError(f"{p}: pattern: expected a pattern spec string, got {pattern!r}")
        views = data.get("views", [])
        if not isinstance(views, list):
            raise ConfigError(f"{p}: views: expected a list of names")
        size = data["image_size"]
        if not isinstance(size, list) or len(size) != 2:
            raise ConfigError(f"{p}: image_size: expected [w, h], got {size!r}")
        try:
            return cls(
                camera_matrix=data["camera_matrix"],
                dist_coeffs=data.get("dist_coeffs", []),
                image_size=(size[0], size[1]),
                rms_px=None if rms is None else float(rms),
                per_view_rms_px=[float(v) for v in per_view],
                pattern=pattern,
                views=[str(v) for v in views],
            )
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """The keys of camera.toml (and of ``cableref calibrate --json``)."""
        d: dict[str, Any] = {
            "image_size": list(self.image_size),
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
        }
        if self.rms_px is not None:
            d["rms_px"] = float(self.rms_px)
        d["per_view_rms_px"] = [float(v) for v in self.per_view_rms_px]
        if self.views:
            d["views"] = list(self.views)
        if self.pattern is not None:
            d["pattern"] = self.pattern
        return d

    def to_toml(self, path: str | Path) -> None:
        """Write camera.toml atomically (temporary file in the same folder, fsync, rename)."""
        p = Path(path)
        text = "# cableref camera calibration (OpenCV pinhole model; px)\n" + _dump_toml(
            self.to_dict()
        )
        directory = p.parent if str(p.parent) else Path(".")
        if not directory.is_dir():
            raise ConfigError(f"{p}: folder {directory} does not exist")
        atomic_write_text(p, text)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ConfigError(f"cannot write a non-finite number ({v}) to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {type(v).__name__} to TOML")


def _dump_toml(d: dict[str, Any]) -> str:
    lines = []
    for k, v in d.items():
        if k == "camera_matrix":
            rows = ",\n    ".join(_toml_value(r) for r in v)
            lines.append(f"{k} = [\n    {rows},\n]")
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"
