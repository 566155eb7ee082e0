"""The measurement phase: the paper's WMA filter, window aggregation and the procedure's c, R_gp.

A window of frames becomes one pose: frames without the pattern or with a high reprojection error
are dropped, outliers are rejected robustly (median and MAD of the positions and of the rotation
deviations), and the rest goes through the weighted moving average (WMA) of the paper (section
4.2): linear weights ``1, 2, ..., n``, the newest frame weighing most. Rotations are averaged as
unit quaternions (the eigenvector method, Markley et al. 2007), never as Euler angles.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cableref.base.domain import MOUNTINGS, Mounting
from cableref.base.errors import VisionError
from cableref.robot import rotation
from cableref.vision.measurement import PoseMeasurement


def mean_rotation(
    rotations: Sequence[NDArray[Any]] | NDArray[Any], weights: NDArray[Any] | None = None
) -> NDArray[np.float64]:
    """Weighted mean of rotation matrices: the dominant eigenvector of ``sum w q q^T``."""
    rs = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    if len(rs) == 0:
        raise VisionError("mean_rotation: no rotations to average")
    w = np.ones(len(rs)) if weights is None else np.asarray(weights, dtype=np.float64)
    # q and -q are the same rotation: the outer products do not care about the sign
    qs = np.array([rotation.quaternion_from_matrix(r) for r in rs])
    m = (qs * w[:, None]).T @ qs
    _vals, vecs = np.linalg.eigh(m)
    return rotation.matrix_from_quaternion(vecs[:, -1])


def rotation_vector(R: NDArray[Any]) -> NDArray[np.float64]:
    return rotation.log(R)


def mean_pose(
    poses: Sequence[NDArray[Any]] | NDArray[Any], weights: NDArray[Any] | None = None
) -> NDArray[np.float64]:
    """Weighted mean of 4 x 4 poses: weighted mean translation, quaternion mean rotation."""
    ts = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    w = np.ones(len(ts)) if weights is None else np.asarray(weights, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = mean_rotation(ts[:, :3, :3], w)
    T[:3, 3] = (ts[:, :3, 3] * w[:, None]).sum(axis=0) / w.sum()
    return T


def wma_weights(n: int) -> NDArray[np.float64]:
    """The WMA's linear weights ``1..n`` (oldest to newest), normalised to sum 1."""
    w = np.arange(1, n + 1, dtype=np.float64)
    return np.asarray(w / w.sum(), dtype=np.float64)


class WMAFilter:
    """Streaming weighted moving average of poses over the last ``window`` samples."""

    def __init__(self, window: int = 10) -> None:
        if window < 1:
            raise VisionError(f"WMA window must be >= 1, got {window}")
        self.window = int(window)
        self._buf: deque[NDArray[np.float64]] = deque(maxlen=self.window)

    def reset(self) -> None:
        self._buf.clear()

    def __len__(self) -> int:
        return len(self._buf)

    def update(self, T: NDArray[Any]) -> NDArray[np.float64]:
        """Add one pose (4 x 4) and return the filtered pose."""
        self._buf.append(np.asarray(T, dtype=np.float64).reshape(4, 4).copy())
        return self.value

    @property
    def value(self) -> NDArray[np.float64]:
        if not self._buf:
            raise VisionError("WMA filter: no samples yet")
        return mean_pose(list(self._buf), wma_weights(len(self._buf)))


def wma(poses: Sequence[NDArray[Any]], window: int | None = None) -> NDArray[np.float64]:
    """The WMA's output after the last of ``poses`` (oldest first): what :class:`WMAFilter`
    gives after the last update, computed once on the last ``window`` poses (not at every step:
    that made a 360-frame window cost 0.4 s)."""
    if len(poses) == 0:
        raise VisionError("WMA filter: no poses")
    n = window or len(poses)
    if n < 1:
        raise VisionError(f"WMA window must be >= 1, got {n}")
    last = [np.asarray(p, dtype=np.float64).reshape(4, 4) for p in poses[-n:]]
    return mean_pose(last, wma_weights(len(last)))


def procedure_pose(
    T_cw: NDArray[Any], mounting: Mounting
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The procedure's ``(c, R_gp)`` from a pattern-to-camera pose (docs/DESIGN.md conventions).

    ``camera_fixed`` (homing; G = camera, P' = pattern): ``c = t``, ``R_gp = R``.
    ``camera_on_platform`` (G = pattern, P' = camera): ``c = -R^T t``, ``R_gp = R^T``.
    """
    T = np.asarray(T_cw, dtype=np.float64).reshape(4, 4)
    R, t = T[:3, :3], T[:3, 3]
    if mounting == "camera_fixed":
        return t.copy(), R.copy()
    if mounting == "camera_on_platform":
        return -R.T @ t, R.T.copy()
    raise VisionError(f"mounting {mounting!r} is not one of {', '.join(MOUNTINGS)}")


@dataclass(frozen=True)
class PoseEstimate:
    """One pose from a window of frames.

    ``T_cw`` (pattern to camera, m) is the WMA of the kept frames; ``std_mm`` and ``std_deg`` are
    the per-frame spread (1 sigma) of the kept frames in position (camera axes) and in rotation
    (small rotations about the camera axes). ``n_frames`` frames were kept of ``n_total``:
    ``n_missing`` had no pattern, ``n_high_error`` a high reprojection error, ``n_outliers`` were
    rejected as outliers.
    """

    T_cw: NDArray[np.float64]
    std_mm: NDArray[np.float64]
    std_deg: NDArray[np.float64]
    n_frames: int
    n_total: int
    n_missing: int
    n_high_error: int
    n_outliers: int
    reprojection_rms_px: float

    def procedure_pose(self, mounting: Mounting) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(c, R_gp)`` for ``"camera_fixed"`` or ``"camera_on_platform"``."""
        return procedure_pose(self.T_cw, mounting)

    def to_dict(self) -> dict[str, Any]:
        return {
            "T_cw": self.T_cw.tolist(),
            "std_mm": self.std_mm.tolist(),
            "std_deg": self.std_deg.tolist(),
            "n_frames": self.n_frames,
            "n_total": self.n_total,
            "n_missing": self.n_missing,
            "n_high_error": self.n_high_error,
            "n_outliers": self.n_outliers,
            "reprojection_rms_px": self.reprojection_rms_px,
        }


def _mad_inliers(x: NDArray[np.float64], k: float, floor: float) -> NDArray[np.bool_]:
    med = np.median(x, axis=0)
    scale = np.maximum(1.4826 * np.median(np.abs(x - med), axis=0), floor)
    return np.asarray(np.all(np.abs(x - med) <= k * scale, axis=1), dtype=np.bool_)


def aggregate(
    measurements: Iterable[PoseMeasurement | None],
    *,
    max_reprojection_px: float = 1.0,
    outlier_k: float = 4.0,
    min_frames: int = 3,
    window: int | None = None,
) -> PoseEstimate:
    """One pose from a window of frames (oldest first; None for a frame without the pattern).

    Drops missing frames and those above ``max_reprojection_px``; rejects frames whose position
    or rotation deviates from the median by more than ``outlier_k`` robust sigmas (1.4826 MAD,
    at least 1 um and 1 urad); applies the WMA (over ``window`` frames, default all kept frames).
    Raises VisionError if fewer than ``min_frames`` frames remain.
    """
    ms = list(measurements)
    n_total = len(ms)
    found = [m for m in ms if m is not None]
    n_missing = n_total - len(found)
    good = [m for m in found if m.reprojection_rms_px <= max_reprojection_px]
    n_high = len(found) - len(good)
    if len(good) < max(1, min_frames):
        raise VisionError(
            f"only {len(good)} usable frames of {n_total} (need {min_frames}): {n_missing} "
            f"without the pattern, {n_high} above {max_reprojection_px} px reprojection error"
        )
    ts = np.array([m.T_cw[:3, 3] for m in good])
    rs = np.array([m.T_cw[:3, :3] for m in good])
    r_ref = mean_rotation(rs)
    dev = np.array([rotation_vector(r @ r_ref.T) for r in rs])
    keep = _mad_inliers(ts, outlier_k, 1e-6) & _mad_inliers(dev, outlier_k, 1e-6)
    if int(keep.sum()) < max(1, min_frames):
        keep = np.ones(len(good), dtype=bool)  # no consensus: keep all rather than guess
    kept = [m for m, k in zip(good, keep, strict=True) if k]
    T = wma([m.T_cw for m in kept], window)
    kt = ts[keep]
    kdev = np.array([rotation_vector(m.T_cw[:3, :3] @ T[:3, :3].T) for m in kept])
    ddof = 1 if len(kept) > 1 else 0
    return PoseEstimate(
        T_cw=T,
        std_mm=np.std(kt, axis=0, ddof=ddof) * 1000.0,
        std_deg=np.degrees(np.std(kdev, axis=0, ddof=ddof)),
        n_frames=len(kept),
        n_total=n_total,
        n_missing=n_missing,
        n_high_error=n_high,
        n_outliers=len(good) - len(kept),
        reprojection_rms_px=float(np.mean([m.reprojection_rms_px for m in kept])),
    )
