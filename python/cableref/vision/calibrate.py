"""Camera calibration (Zhang's method through OpenCV's calibrateCamera / calibrateCameraRO)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import VisionError
from cableref.vision._image import as_gray, load_gray
from cableref.vision.camera_model import Camera
from cableref.vision.pattern import Corners, Detector, Pattern

ImageInput = str | Path | NDArray[np.uint8]


@dataclass
class CalibrationResult:
    """The calibrated camera and what happened to every view (views named by file name)."""

    camera: Camera
    rms_px: float
    per_view_rms_px: dict[str, float]
    used: list[str]
    missing: list[str] = field(default_factory=list)
    outliers: dict[str, float] = field(default_factory=dict)
    outlier_threshold_px: float | None = None
    flags: int = 0
    release_object: bool = False
    corners: dict[str, Corners] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        d = self.camera.to_dict()
        d["views"] = list(self.used)
        d["missing"] = list(self.missing)
        d["outliers"] = {k: float(v) for k, v in self.outliers.items()}
        d["flags"] = int(self.flags)
        d["release_object"] = bool(self.release_object)
        return d


def _load(img: ImageInput, name: str) -> NDArray[np.uint8]:
    if isinstance(img, str | Path):
        return load_gray(img)
    return as_gray(img, name)


def calibrate(
    images: Sequence[ImageInput],
    pattern: Pattern | str,
    *,
    detector: Detector | None = None,
    subpix_window: int | None = 11,
    fix_aspect_ratio: bool = False,
    flags: int = 0,
    release_object: bool = False,
    outlier_factor: float | None = 3.0,
    outlier_min_px: float = 0.5,
    min_views: int = 3,
    names: Sequence[str] | None = None,
    plot: str | Path | None = None,
) -> CalibrationResult:
    """Calibrate a camera from views of a pattern.

    Corners: the classic detector with cornerSubPix (``subpix_window`` 11 means 11 x 11 as in
    OpenCV's tutorial; None picks it from the corner spacing), ``detector="sb"`` for
    findChessboardCornersSB, ChArUco boards with the ChArUco detector. ``fix_aspect_ratio`` adds
    CALIB_FIX_ASPECT_RATIO (fx = fy) to ``flags`` (other ``cv2.CALIB_*`` flags). With
    ``release_object`` the calibration is calibrateCameraRO (the board's printed geometry is
    refined too; chessboards only). Views without the pattern are listed in ``missing``; views
    whose RMS exceeds ``outlier_factor`` times the median (and ``outlier_min_px``) are left out,
    listed in ``outliers`` and the calibration is redone. ``plot`` writes a PNG of the per-view
    errors and of the image coverage.
    """
    pat = Pattern.parse(pattern) if isinstance(pattern, str) else pattern
    if len(images) == 0:
        raise VisionError("calibrate: no images given")
    if names is None:
        names = [
            Path(im).name if isinstance(im, str | Path) else f"view{i}"
            for i, im in enumerate(images)
        ]
    if len(names) != len(images):
        raise VisionError("calibrate: names and images differ in length")
    if release_object and pat.kind != "chessboard":
        raise VisionError("calibrate: release_object (calibrateCameraRO) needs a chessboard")
    if fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO

    size, found, missing = _detect_all(images, names, pat, detector, subpix_window)
    if len(found) < min_views:
        raise VisionError(
            f"calibrate: the pattern {pat} was found in {len(found)} of {len(images)} images, "
            f"need at least {min_views}"
            + (f" (not found in: {', '.join(missing)})" if missing else "")
        )

    used = list(found)
    outliers: dict[str, float] = {}
    threshold: float | None = None
    while True:
        rms, camera_matrix, dist, per_view = _run(
            [found[n] for n in used], size, flags, release_object, pat
        )
        if outlier_factor is None:
            break
        threshold = max(outlier_factor * float(np.median(per_view)), outlier_min_px)
        bad = {n: float(e) for n, e in zip(used, per_view, strict=True) if e > threshold}
        if not bad or len(used) - len(bad) < min_views:
            break
        outliers.update(bad)
        used = [n for n in used if n not in bad]

    per_view_d = {n: float(e) for n, e in zip(used, per_view, strict=True)}
    camera = Camera(
        camera_matrix=camera_matrix,
        dist_coeffs=dist.reshape(-1),
        image_size=size,
        rms_px=float(rms),
        per_view_rms_px=[per_view_d[n] for n in used],
        pattern=pat.canonical_spec,
        views=list(used),
    )
    result = CalibrationResult(
        camera=camera,
        rms_px=float(rms),
        per_view_rms_px=per_view_d,
        used=used,
        missing=missing,
        outliers=outliers,
        outlier_threshold_px=threshold,
        flags=flags,
        release_object=release_object,
        corners=found,
    )
    if plot is not None:
        plot_calibration(result, plot)
    return result


def _detect_all(
    images: Sequence[ImageInput],
    names: Sequence[str],
    pat: Pattern,
    detector: Detector | None,
    subpix_window: int | None,
) -> tuple[tuple[int, int], dict[str, Corners], list[str]]:
    """The image size and the pattern's corners in every view where it is found (by name), and
    the names of those where it is not; every view must have the first one's size."""
    size: tuple[int, int] | None = None
    size_from = ""
    found: dict[str, Corners] = {}
    missing: list[str] = []
    for img, name in zip(images, names, strict=True):
        gray = _load(img, name)
        h, w = gray.shape
        if size is None:
            size, size_from = (w, h), name
        elif (w, h) != size:
            raise VisionError(
                f"{name}: image is {w}x{h} px but {size_from} is {size[0]}x{size[1]} px; "
                "all views must come from the same camera mode"
            )
        c = pat.detect(gray, detector=detector, subpix_window=subpix_window)
        if c is None:
            missing.append(name)
        else:
            found[name] = c
    assert size is not None
    return size, found, missing


def _run(
    views: list[Corners], size: tuple[int, int], flags: int, release_object: bool, pat: Pattern
) -> tuple[float, NDArray[np.float64], NDArray[np.float64], list[float]]:
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
    k0 = np.eye(3)
    try:
        if release_object:
            fixed = pat.cols - 1  # the top-right inner corner, as OpenCV's sample does
            rms, k, d, rvecs, tvecs, new_obj = cv2.calibrateCameraRO(
                obj, img, size, fixed, k0, np.zeros(5), flags=flags
            )
            obj = [np.asarray(new_obj, dtype=np.float32).reshape(-1, 3)] * len(views)
        else:
            rms, k, d, rvecs, tvecs = cv2.calibrateCamera(
                obj, img, size, k0, np.zeros(5), flags=flags
            )
    except cv2.error as exc:
        raise VisionError(f"calibrate: OpenCV calibration failed: {exc.err}") from None
    per_view = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        p, _ = cv2.projectPoints(o, r, t, k, d)
        e = p.reshape(-1, 2) - i.reshape(-1, 2)
        per_view.append(float(np.sqrt(np.mean(np.sum(e * e, axis=1)))))
    return float(rms), np.asarray(k, dtype=np.float64), np.asarray(d, dtype=np.float64), per_view


def plot_calibration(result: CalibrationResult, path: str | Path) -> None:
    """PNG: per-view RMS (outliers in red) and the coverage of the image by the used corners."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result.per_view_rms_px) + list(result.outliers)
    errs = list(result.per_view_rms_px.values()) + list(result.outliers.values())
    colours = ["tab:blue"] * len(result.per_view_rms_px) + ["tab:red"] * len(result.outliers)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    ax1.bar(range(len(names)), errs, color=colours)
    ax1.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    ax1.axhline(result.rms_px, color="k", lw=1, ls="--", label=f"overall {result.rms_px:.3f} px")
    if result.outlier_threshold_px is not None:
        ax1.axhline(
            result.outlier_threshold_px, color="tab:red", lw=1, ls=":", label="outlier limit"
        )
    ax1.set_ylabel("reprojection RMS [px]")
    ax1.set_title("per-view error (red: left out)")
    ax1.legend(fontsize=8)
    w, h = result.camera.image_size
    for n in result.used:
        pts = result.corners[n].image_points
        hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)
        ax2.fill(hull[:, 0], hull[:, 1], alpha=0.08, color="tab:blue")
        ax2.plot(pts[:, 0], pts[:, 1], ".", ms=2)
    ax2.set_xlim(0, w)
    ax2.set_ylim(h, 0)
    ax2.set_aspect("equal")
    ax2.set_title(f"coverage: {len(result.used)} views, {w}x{h} px")
    fig.tight_layout()
    p = Path(path)
    try:
        fig.savefig(p, dpi=100)
    except OSError as exc:
        raise VisionError(f"{p}: cannot write the plot ({exc.strerror})") from None
    finally:
        plt.close(fig)
