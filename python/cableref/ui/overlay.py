"""What the live image shows over the camera frame: the detected corners, the pattern's axes and
the target's *ghost*, the pattern where it would appear at the target pose.

The target stores the pose of P' in G (``c``, ``R_gp``; docs/DESIGN.md, "Frames"). With the camera
fixed (homing) G is the camera and P' the pattern, so the target is the pattern's pose in the
camera frame; with the camera on the platform G is the pattern and P' the camera, so the pattern's
pose in the camera frame is its inverse. The ghost is the pattern's corners projected with that
pose through the calibrated camera: when the platform is at the target the ghost lies on the
detected corners, and the way from the one to the other is the way the platform must go.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.domain import Mounting
from cableref.procedure.targets import Target
from cableref.vision import Camera, Pattern, SceneReference

F64 = NDArray[np.float64]

# BGR colours (OpenCV order)
DETECTED = (0, 220, 0)
GHOST = (255, 0, 255)
AXES = ((0, 0, 255), (0, 200, 0), (255, 80, 0))  # x red, y green, z blue


def target_pose_in_camera(target: Target, mounting: Mounting) -> F64:
    """``T_cw`` at the target: the pattern's pose in the camera frame (4 x 4, m)."""
    T = np.eye(4)
    T[:3, :3] = target.R
    T[:3, 3] = target.c
    if mounting == "camera_fixed":
        return T
    return np.asarray(np.linalg.inv(T), dtype=np.float64)


def project(camera: Camera, T_cw: F64, points_w: F64) -> F64:
    """Points of the pattern frame, ``(N, 3)`` m, projected to pixels ``(N, 2)`` at ``T_cw``."""
    rvec = cv2.Rodrigues(np.ascontiguousarray(T_cw[:3, :3]))[0]
    img, _ = cv2.projectPoints(
        np.asarray(points_w, dtype=np.float64).reshape(-1, 3),
        rvec,
        np.ascontiguousarray(T_cw[:3, 3]),
        camera.camera_matrix,
        camera.dist_coeffs,
    )
    return np.asarray(img, dtype=np.float64).reshape(-1, 2)


def ghost_points(camera: Camera, pattern: Pattern, target: Target, mounting: Mounting) -> F64:
    """The pattern's corners (in :attr:`Pattern.object_points` order) at the target, in pixels;
    for a scene, the reference view's corners (where they lie when the platform is at the
    target)."""
    if pattern.kind == "scene":
        ref = target.extra.get("scene")
        return np.zeros((0, 2)) if ref is None else SceneReference.from_dict(ref).track_points
    return project(camera, target_pose_in_camera(target, mounting), pattern.object_points)


def axes_points(camera: Camera, pattern: Pattern, T_cw: F64) -> F64:
    """The origin and the ends of the pattern's x, y, z axes (three squares long), in pixels."""
    s = 3.0 * pattern.square or 0.08  # a scene has no squares: 8 cm axes
    pts = np.array([[0, 0, 0], [s, 0, 0], [0, s, 0], [0, 0, -s]], dtype=np.float64)
    return project(camera, T_cw, pts)


@dataclass(frozen=True)
class Overlay:
    """What to draw over one frame (pixels); any part may be missing."""

    detected: F64 | None = None  # (N, 2) detected corners
    axes: F64 | None = None  # (4, 2) origin, x, y, z ends at the measured pose
    ghost: F64 | None = None  # (M, 2) corners at the target
    ghost_axes: F64 | None = None
    grid: tuple[int, int] | None = None  # the pattern's inner corners (cols, rows)


def _pt(p: F64) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def _outline(pts: F64, grid: tuple[int, int] | None) -> list[F64]:
    """The ghost as its outer rectangle and grid lines when the corners form the full grid."""
    if grid is None or pts.shape[0] != grid[0] * grid[1]:
        return []
    g = pts.reshape(grid[1], grid[0], 2)
    return [g[0, :], g[-1, :], g[:, 0], g[:, -1]]


@functools.lru_cache(maxsize=16)
def _offsets(r: int, width: int) -> NDArray[np.int64]:
    """The pixel offsets (dx, dy) of a disk of radius ``r`` (``width`` 0) or of a ring of that
    radius and ``width``."""
    d = np.arange(-r - width, r + width + 1)
    dx, dy = np.meshgrid(d, d)
    dist = np.hypot(dx, dy)
    mask = dist <= r + 0.5 if width == 0 else np.abs(dist - r) <= width / 2 + 0.25
    return np.stack([dx[mask], dy[mask]], axis=1).astype(np.int64)


def _stamp(out: NDArray[np.uint8], pts: F64, offsets: NDArray[np.int64], colour: Any) -> None:
    """One marker at each point, all in one array operation (no call per point: a call into
    OpenCV per corner hands the interpreter's lock back and forth with the measuring loop)."""
    h, w = out.shape[:2]
    p = np.round(np.asarray(pts, dtype=np.float64)).astype(np.int64).reshape(-1, 2)
    xs = (p[:, :1] + offsets[:, 0]).ravel()
    ys = (p[:, 1:2] + offsets[:, 1]).ravel()
    keep = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    out[ys[keep], xs[keep]] = colour


def draw(image: NDArray[np.uint8], ov: Overlay) -> NDArray[np.uint8]:
    """A copy of the BGR ``image`` with the overlay drawn on it."""
    out = image.copy()
    h, w = out.shape[:2]
    r = max(2, int(round(min(h, w) / 240)))
    lw = max(1, r // 2)
    if ov.ghost is not None:
        for line in _outline(ov.ghost, ov.grid):
            cv2.polylines(out, [np.round(line).astype(np.int32)], False, GHOST, lw, cv2.LINE_AA)
        _stamp(out, ov.ghost, _offsets(r + 1, lw), GHOST)
    if ov.ghost_axes is not None:
        for k in range(3):
            cv2.line(out, _pt(ov.ghost_axes[0]), _pt(ov.ghost_axes[k + 1]), GHOST, lw, cv2.LINE_AA)
    if ov.detected is not None:
        _stamp(out, ov.detected, _offsets(r, 0), DETECTED)
    if ov.axes is not None:
        for k in range(3):
            cv2.arrowedLine(
                out, _pt(ov.axes[0]), _pt(ov.axes[k + 1]), AXES[k], 2 * lw, cv2.LINE_AA, 0, 0.15
            )
    return out


__all__ = [
    "Overlay",
    "axes_points",
    "draw",
    "ghost_points",
    "project",
    "target_pose_in_camera",
]
