"""The plane geometry of the scene sensor (:mod:`cableref.vision.scene`): undistorted
coordinates, the homography of a plane and its decomposition into the physically valid motion
(``decomposeHomographyMat``), the plane's distance from a probe move, and the scene frame S."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import VisionError
from cableref.vision.camera_model import Camera

F64 = NDArray[np.float64]

#: Below this ``|t / d|`` a homography is "almost no motion" (see :func:`decompose_homography`).
SMALL_MOTION = 0.02


def undistort(camera: Camera, pts: F64) -> F64:
    """Normalised undistorted coordinates ``(N, 2)`` of pixels ``(N, 2)``."""
    if len(pts) == 0:
        return np.zeros((0, 2))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-9)
    und = cv2.undistortPoints(
        pts.reshape(-1, 1, 2).astype(np.float64),
        camera.camera_matrix,
        camera.dist_coeffs,
        None,
        None,
        None,
        crit,
    )
    return np.asarray(und, dtype=np.float64).reshape(-1, 2)


def distort(camera: Camera, m: F64) -> F64:
    """Pixels ``(N, 2)`` of normalised coordinates ``(N, 2)`` (the camera's distortion)."""
    pts = np.c_[m, np.ones(len(m))]
    img, _ = cv2.projectPoints(
        pts, np.zeros(3), np.zeros(3), camera.camera_matrix, camera.dist_coeffs
    )
    return np.asarray(img, dtype=np.float64).reshape(-1, 2)


def _angle(a: F64, b: F64) -> float:
    c = float(np.dot(a, b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300))
    return math.acos(max(-1.0, min(1.0, c)))


def rotation_angle(R: F64) -> float:
    return math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0)))


@dataclass(frozen=True)
class Decomposition:
    """One solution of a homography ``H = R + t n^T / d`` (reference camera 1 to camera 2):
    ``X2 = R X1 + t``; ``t_over_d`` is ``t / d``; ``normal`` the plane's unit normal in camera 1
    (pointing away from it). ``margin`` is how much better it scored than the runner-up
    (rad; large: unambiguous); ``n_valid`` how many solutions were physically valid."""

    R: F64
    t_over_d: F64
    normal: F64
    margin: float
    n_valid: int


def normalise_homography(H: F64, m1: F64) -> F64:
    """``H`` scaled to unit middle singular value, with the sign that puts the reference points in
    front of camera 2 (``(H m1)_z > 0``); ``m1`` ``(N, 2)`` normalised reference coordinates."""
    Hn: F64 = np.asarray(H, dtype=np.float64) / float(np.linalg.svd(H, compute_uv=False)[1])
    z = (np.c_[m1, np.ones(len(m1))] @ Hn.T)[:, 2]
    if np.median(z) < 0:
        Hn = -Hn
    return Hn


def decompose_homography(
    H: F64,
    m1: F64,
    *,
    normal: F64 | None = None,
    R_prior: F64 | None = None,
    t_prior: F64 | None = None,
) -> Decomposition:
    """The physically valid solution of the homography ``H`` (normalised coordinates: ``K = I``,
    ``m2 ~ H m1``) nearest the priors.

    Valid: every reference point (``m1``, ``(N, 2)``) is in front of camera 1 (``n . m1 > 0``);
    this leaves two of OpenCV's four. Of those, the one whose normal is nearest ``normal`` (the
    known plane); and with ``R_prior`` (a known or the last rotation) and ``t_prior`` (the last
    ``t / d``) the one nearest them too (continuity). With no prior at all, the one facing
    camera 1 most squarely. Raises VisionError when no solution is valid."""
    Hn = normalise_homography(H, m1)
    n_sol, Rs, ts, ns = cv2.decomposeHomographyMat(Hn, np.eye(3))
    rays = np.c_[m1, np.ones(len(m1))]
    cands: list[tuple[float, F64, F64, F64]] = []
    for i in range(int(n_sol)):
        n = np.asarray(ns[i], dtype=np.float64).reshape(3)
        if not np.linalg.norm(n) > 1e-9:  # a pure rotation: the plane is not seen
            n = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, np.float64)
        R = np.asarray(Rs[i], dtype=np.float64)
        t = np.asarray(ts[i], dtype=np.float64).reshape(3)
        front = rays @ n
        # the points in front of camera 1 (allowing a stray outlier); with no translation to
        # speak of, the normal is undetermined and every solution is the same motion
        if np.mean(front > 0) < 0.95 and np.linalg.norm(t) > 1e-3:
            continue
        score = 0.0
        if normal is not None:
            score += _angle(n, np.asarray(normal, dtype=np.float64))
        if R_prior is not None:
            score += rotation_angle(R @ np.asarray(R_prior, dtype=np.float64).T)
        if t_prior is not None:
            score += float(np.linalg.norm(t - np.asarray(t_prior, dtype=np.float64)))
        if normal is None and R_prior is None and t_prior is None:
            score = _angle(n, np.array([0.0, 0.0, 1.0]))
        cands.append((score, R, t, n))
    if not cands:
        # Almost no motion (|t/d| at the noise floor): the normal is noise and may fail the
        # visibility test, yet every solution is nearly the same motion; the priors pick one and
        # the refinement on the tracked corners does the rest.
        small = [i for i in range(int(n_sol)) if np.linalg.norm(ts[i]) < SMALL_MOTION]
        for i in small:
            R = np.asarray(Rs[i], dtype=np.float64)
            t = np.asarray(ts[i], dtype=np.float64).reshape(3)
            n = np.asarray(normal if normal is not None else [0.0, 0.0, 1.0], dtype=np.float64)
            score = 0.0 if R_prior is None else rotation_angle(R @ np.asarray(R_prior).T)
            cands.append((score + float(np.linalg.norm(t)), R, t, n))
    if not cands:
        raise VisionError("homography: no physically valid decomposition (points behind a camera)")
    cands.sort(key=lambda c: c[0])
    # solutions that are one and the same (t parallel to n) are no ambiguity
    distinct = [
        c
        for c in cands[1:]
        if rotation_angle(c[1] @ cands[0][1].T) > 1e-6 or _angle(c[3], cands[0][3]) > 1e-6
    ]
    margin = distinct[0][0] - cands[0][0] if distinct else math.inf
    s, R, t, n = cands[0]
    return Decomposition(
        R=R, t_over_d=t, normal=n / np.linalg.norm(n), margin=margin, n_valid=len(cands)
    )


def distance_from_probe(H: F64, m1: F64, probe_length_m: float) -> tuple[float, F64, Decomposition]:
    """The plane's distance ``d`` (m) and normal at the reference view, from the homography of a
    probe move: the sensor part on the platform translated by ``probe_length_m`` (the robot
    knows how far it moved), without rotating. The solution is the one whose rotation is nearest
    the identity; ``|t / d|`` then gives ``d = L / |t / d|``."""
    if not (math.isfinite(probe_length_m) and probe_length_m > 0):
        raise VisionError(f"probe length: must be > 0 m, got {probe_length_m}")
    dec = decompose_homography(H, m1, R_prior=np.eye(3))
    k = float(np.linalg.norm(dec.t_over_d))
    if k < 1e-4:
        raise VisionError(
            "probe move: the view did not change (|t/d| below 1e-4); is the platform moving?"
        )
    return probe_length_m / k, dec.normal, dec


def scene_frame(normal: F64, distance: float) -> F64:
    """``T_cs`` (scene to reference camera) of the plane ``n . X = d`` (see the module)."""
    n = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    if n[2] <= 0.05:
        raise VisionError(
            f"scene plane: its normal {n.round(3).tolist()} does not face the camera (the optical "
            "axis must meet the plane in front of it)"
        )
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, n])
    T[:3, 3] = np.array([0.0, 0.0, distance / n[2]])
    return T


def back_project(m: F64, normal: F64, distance: float, T_cs: F64) -> F64:
    """Scene-frame points ``(N, 3)`` of normalised reference coordinates on the plane."""
    rays = np.c_[m, np.ones(len(m))]
    s = distance / (rays @ normal)
    X = rays * s[:, None]
    return np.asarray((X - T_cs[:3, 3]) @ T_cs[:3, :3], dtype=np.float64)


def plane_transfer(camera: Camera, H: F64, pts: F64) -> F64:
    """Pixels ``(N, 2)`` in the current view of reference pixels ``pts`` ``(N, 2)`` on the plane
    of the homography ``H`` (normalised coordinates, reference to current; with distortion)."""
    m = np.c_[undistort(camera, pts), np.ones(len(pts))] @ np.asarray(H, np.float64).T
    return distort(camera, m[:, :2] / m[:, 2:3])


#: A homography whose local linear part departs from a translation by more than this (Frobenius
#: norm of ``J - I`` at the image centre or corners) is tracked on a warped view
#: (:func:`warp_to_reference`): Lucas-Kanade assumes the window only shifts.
WARP_BEYOND = 0.03
_GRID_PX = 16


def needs_warp(camera: Camera, H: F64) -> bool:
    """True when the plane's motion ``H`` (normalised, reference to current) turns, scales or
    shears the view enough to bias a translation-only window tracker (:data:`WARP_BEYOND`)."""
    w, h = camera.image_size
    c = np.array([[0.5 * w, 0.5 * h], [0.1 * w, 0.1 * h], [0.9 * w, 0.1 * h], [0.1 * w, 0.9 * h]])
    c = np.vstack([c, [0.9 * w, 0.9 * h]])
    p = np.vstack([c, c + [4.0, 0.0], c + [0.0, 4.0]])
    q = plane_transfer(camera, H, p).reshape(3, -1, 2)
    jx, jy = (q[1] - q[0]) / 4.0, (q[2] - q[0]) / 4.0
    dev = np.hypot(np.hypot(jx[:, 0] - 1.0, jx[:, 1]), np.hypot(jy[:, 0], jy[:, 1] - 1.0))
    return bool(np.max(dev) > WARP_BEYOND)


def warp_to_reference(camera: Camera, H: F64, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """``image`` (the current view) resampled into the reference view's geometry through the
    plane's homography ``H`` (normalised, reference to current; distortion on both sides): each
    reference pixel takes the grey value where the plane puts it in ``image`` (0 outside). The
    map is computed on a 16 px grid and interpolated (exact without distortion)."""
    w, h = camera.image_size
    if not np.any(camera.dist_coeffs):
        K = camera.camera_matrix
        Hp = K @ np.asarray(H, np.float64) @ np.linalg.inv(K)
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        return np.asarray(cv2.warpPerspective(image, Hp, (w, h), flags=flags), np.uint8)
    pad = _GRID_PX
    wp, hp = w + 2 * pad, h + 2 * pad
    gw, gh = -(-wp // _GRID_PX), -(-hp // _GRID_PX)
    # grid samples where cv2.resize (bilinear) puts its source pixels, so the upsampled map
    # interpolates them; padded by a cell so the clamped border lies outside the image
    xs = (np.arange(gw) + 0.5) * wp / gw - 0.5 - pad
    ys = (np.arange(gh) + 0.5) * hp / gh - 0.5 - pad
    gx, gy = np.meshgrid(xs, ys)
    q = plane_transfer(camera, H, np.c_[gx.ravel(), gy.ravel()]).reshape(gh, gw, 2)
    full = cv2.resize(q.astype(np.float32), (wp, hp), interpolation=cv2.INTER_LINEAR)
    m = np.ascontiguousarray(full[pad : pad + h, pad : pad + w])
    out = cv2.remap(image, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderValue=0)
    return np.asarray(out, np.uint8)


def view_overlap(camera: Camera, grid: F64, H: F64) -> float:
    """The fraction of ``grid`` (normalised reference coordinates ``(N, 2)``, a grid over the
    reference view) that the homography ``H`` (normalised, reference to current) puts in front
    of the camera and inside its frame."""
    q = np.c_[grid, np.ones(len(grid))] @ np.asarray(H, np.float64).T
    front = q[:, 2] > 1e-9
    if not front.any():
        return 0.0
    px = distort(camera, q[front, :2] / q[front, 2:3])
    w, h = camera.image_size
    inside = (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
    return float(inside.sum()) / len(grid)


__all__ = [
    "Decomposition",
    "back_project",
    "decompose_homography",
    "distance_from_probe",
    "distort",
    "needs_warp",
    "normalise_homography",
    "plane_transfer",
    "rotation_angle",
    "scene_frame",
    "undistort",
    "view_overlap",
    "warp_to_reference",
]
