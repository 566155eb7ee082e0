"""Chessboard tracking between consecutive frames: the last frame's corners, refined in place.

A full detection (``findChessboardCorners``) costs most of a frame's time. When the previous
frame's corners are known and the board moved little, ``cornerSubPix`` started at those corners
finds the new ones directly. The result is used only when it passes every check below; otherwise
the caller falls back to a full detection, so tracking can cost a frame's accuracy never.

The checks, each against a failure seen in practice:

- every corner, with its refinement window, inside the image (a board leaving the image);
- no corner moved more than a fraction of the corner spacing (a fast motion: cornerSubPix
  would lock onto a neighbouring corner and shift the whole grid by a square);
- every refined point is a chessboard corner, point-symmetric about itself (a motion larger
  than the refinement window: cornerSubPix stays where it started, on an edge or a flat patch,
  and the stale grid would pass every other check);
- the squares' colours, sampled through the plane's homography, still alternate as the board
  frame says (a grid shifted by one square along a row or column reverses them), with a contrast
  near the full detection's (an occluder over the board);
- the ring of squares just outside the inner corners, side by side, still alternates (a grid
  shifted by one square diagonally keeps the inner colours, but puts one outer ring on the
  board's white margin);
- the PnP reprojection error stays near the full detection's (corners pulled off the board).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.vision.camera_model import Camera
from cableref.vision.homography import needs_warp, plane_transfer, warp_to_reference
from cableref.vision.pattern import SUBPIX_CRITERIA, Corners, Pattern, corner_spacing, sample_grey

#: Largest corner motion accepted between two frames, as a fraction of the corner spacing.
MAX_MOTION_FRACTION = 0.3
#: The squares' contrast (white minus black) must keep this fraction of the full detection's.
MIN_CONTRAST_FRACTION = 0.5
#: Each outer ring side's contrast must keep this fraction of the full detection's.
MIN_RING_FRACTION = 0.25
#: Largest :func:`asymmetry` of a tracked corner (true corners: about 0.001 on rendered views,
#: 0.01 with heavy noise; 2 px off a corner: 0.3 or more).
MAX_ASYMMETRY = 0.15


@dataclass
class Track:
    """What a tracked frame starts from: the last corners, the pose and the references."""

    corners: Corners
    rvec: NDArray[np.float64]
    tvec: NDArray[np.float64]
    window: int
    spacing_px: float
    contrast: float
    ring: NDArray[np.float64]  # per side (4,)
    rms_px: float
    asymmetry: float  # the full detection's largest, per corner


def _sample(gray: NDArray[np.uint8], pts: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """:func:`sample_grey` of the points, or None when one lies on or outside the image's edge
    (a square out of view: nothing to compare)."""
    h, w = gray.shape
    x, y = np.rint(pts[:, 0]), np.rint(pts[:, 1])
    if x.min() < 1 or y.min() < 1 or x.max() > w - 2 or y.max() > h - 2:
        return None
    return sample_grey(gray, pts)


@functools.lru_cache(maxsize=8)
def _offsets(half: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    offs = np.arange(-half, half + 1, dtype=np.float32)
    gx, gy = np.meshgrid(offs, offs)
    return gx, gy


def asymmetry(gray: NDArray[np.uint8], pts: NDArray[np.float64], half: int) -> NDArray[np.float64]:
    """How far each point is from a chessboard corner, 0 (a perfect one) to about 1 or more.

    An X-corner looks the same turned by half a turn about itself (opposite squares have the
    same colour, locally under any perspective); an edge turns into its negative and a flat patch
    into noise. The measure: the energy of ``patch - rot180(patch)`` over twice the patch's
    variance, on ``(2 half + 1)``-pixel patches centred on the (sub-pixel) points."""
    k = 2 * half + 1
    gx, gy = _offsets(half)
    p = pts.astype(np.float32)
    mx = (p[:, 0, None, None] + gx).reshape(-1, k)
    my = (p[:, 1, None, None] + gy).reshape(-1, k)
    patches = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    a = patches.reshape(len(pts), k * k).astype(np.float32)
    diff = a - a[:, ::-1]  # a patch flattened row by row, reversed: turned by half a turn
    num = np.einsum("ij,ij->i", diff, diff)
    c = a - a.mean(axis=1, keepdims=True)
    den = 2.0 * np.einsum("ij,ij->i", c, c) + 1e-6
    return np.asarray(num / den, np.float64)


@functools.lru_cache(maxsize=8)
def _squares(cols: int, rows: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The centres of the board's squares in units of the square size, and for each a bin of
    :func:`square_contrast`: ``2 * group + black``, group 0 the inner squares, 1 to 4 the outer
    ring's sides (-x, +x, -y, +y), 5 the ring's corners (not scored)."""
    jj, ii = np.mgrid[0 : rows + 1, 0 : cols + 1]
    centres = np.stack([ii - 0.5, jj - 0.5], axis=-1).reshape(-1, 2).astype(np.float64)
    group = np.full((rows + 1, cols + 1), 5, np.int64)
    group[1:-1, 1:-1] = 0
    group[1:-1, 0] = 1
    group[1:-1, -1] = 2
    group[0, 1:-1] = 3
    group[-1, 1:-1] = 4
    black = (ii + jj) % 2 == 0
    return centres, (2 * group + black).reshape(-1)


def square_contrast(
    gray: NDArray[np.uint8], pattern: Pattern, image_points: NDArray[np.float64]
) -> tuple[float, NDArray[np.float64]] | None:
    """``(contrast, ring)``: white minus black over the inner squares, and the same for the
    squares just outside the inner corners, per side (-x, +x, -y, +y of the board frame); None
    when a square lies outside the image.

    The square with centre ``((i - 1/2) s, (j - 1/2) s)`` is black when ``i + j`` is even
    (the board frame of :mod:`cableref.vision.pattern`)."""
    obj = pattern.object_points[:, :2] / pattern.square
    H, _ = cv2.findHomography(obj, image_points, 0)
    if H is None:
        return None
    centres, bins = _squares(pattern.cols, pattern.rows)
    img = np.asarray(cv2.perspectiveTransform(centres.reshape(-1, 1, 2), H), np.float64)
    vals = _sample(gray, img.reshape(-1, 2))
    if vals is None:
        return None
    sums = np.bincount(bins, weights=vals, minlength=12)
    counts = np.bincount(bins, minlength=12)
    means = sums / np.maximum(counts, 1)
    score = means[0:10:2] - means[1:10:2]  # white minus black, per group 0..4
    return float(score[0]), np.asarray(score[1:], np.float64)


def _symmetry_half(window: int) -> int:
    # half the refinement window: a point 2 px off a corner is as clear as with the whole
    # window (asymmetry 0.4 to 0.7), at a quarter of the pixels
    return max(4, window // 2)


def start_track(
    gray: NDArray[np.uint8],
    pattern: Pattern,
    corners: Corners,
    rvec: NDArray[np.float64],
    tvec: NDArray[np.float64],
    window: int,
    rms_px: float,
) -> Track | None:
    """A track from a full detection, or None when the pattern cannot be tracked (ChArUco,
    or its outer squares are not all in view)."""
    if pattern.kind != "chessboard":
        return None
    c = square_contrast(gray, pattern, corners.image_points)
    if c is None or c[0] <= 0 or np.any(c[1] <= 0):
        return None
    grid = corners.image_points.reshape(pattern.rows, pattern.cols, 2)
    asym = float(np.max(asymmetry(gray, corners.image_points, _symmetry_half(window))))
    if asym > MAX_ASYMMETRY:
        return None  # a blurred or noisy view: no reference to track against
    return Track(
        corners=corners,
        rvec=rvec,
        tvec=tvec,
        window=window,
        spacing_px=corner_spacing(grid),
        contrast=c[0],
        ring=c[1],
        rms_px=rms_px,
        asymmetry=asym,
    )


def region(track: Track, width: int, height: int) -> tuple[int, int, int, int]:
    """The rectangle ``(x0, y0, x1, y1)`` of a ``width`` x ``height`` image that tracking the next
    frame reads: the track's corners, then one square around them for the outer ring's samples
    (:func:`square_contrast`), the refinement window, and the largest motion it accepts."""
    pts = track.corners.image_points
    pad = (1.0 + MAX_MOTION_FRACTION) * track.spacing_px + track.window + 8.0
    lo = np.floor(pts.min(axis=0) - pad)
    hi = np.ceil(pts.max(axis=0) + pad)
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1, y1 = min(width, int(hi[0]) + 1), min(height, int(hi[1]) + 1)
    return (x0, y0, x1, y1)


def track_corners(
    gray: NDArray[np.uint8],
    pattern: Pattern,
    track: Track,
    origin: tuple[int, int] = (0, 0),
) -> Corners | None:
    """The corners in ``gray`` refined from the track's, or None when a check fails (the caller
    then detects the board afresh). ``gray`` may be a part of the image whose top-left pixel
    is at ``origin`` (what :func:`region` asks for): every check then stays inside that part,
    and a board that reaches its edge fails like one at the image's edge."""
    offset = np.array(origin, dtype=np.float64)
    pred = track.corners.image_points - offset
    h, w = gray.shape
    m = track.window + 2
    if pred[:, 0].min() < m or pred[:, 1].min() < m:
        return None
    if pred[:, 0].max() > w - 1 - m or pred[:, 1].max() > h - 1 - m:
        return None
    refined = cv2.cornerSubPix(
        gray,
        pred.astype(np.float32).reshape(-1, 1, 2),
        (track.window, track.window),
        (-1, -1),
        SUBPIX_CRITERIA,
    ).reshape(-1, 2)
    pts = refined.astype(np.float64)
    if not np.all(np.isfinite(pts)):
        return None
    motion = float(np.max(np.linalg.norm(pts - pred, axis=1)))
    if motion > MAX_MOTION_FRACTION * track.spacing_px:
        return None
    worst = np.max(asymmetry(gray, pts, _symmetry_half(track.window)))
    if worst > max(MAX_ASYMMETRY, 3.0 * track.asymmetry):
        return None
    c = square_contrast(gray, pattern, pts)
    if c is None:
        return None
    contrast, ring = c
    if contrast < MIN_CONTRAST_FRACTION * track.contrast:
        return None
    if np.any(ring < MIN_RING_FRACTION * track.ring):
        return None
    return Corners(pts + offset, track.corners.object_points, track.corners.ids)


def max_rms_px(track: Track) -> float:
    """The reprojection error a tracked frame may have: near the full detection's."""
    return max(3.0 * track.rms_px, track.rms_px + 0.3)


#: A current view whose grey levels (mean or spread over the part it shares with the reference)
#: differ from the reference's by more than these is mapped onto the reference's histogram before
#: Lucas-Kanade (which assumes the same brightness): a change of light or exposure.
GREY_MEAN_DIFF = 8.0
GREY_SPREAD_RATIO = 1.15


def match_grey(
    reference: NDArray[np.uint8], image: NDArray[np.uint8], mask: NDArray[np.uint8] | None
) -> NDArray[np.uint8]:
    """``image`` with its grey levels mapped (a monotone look-up table) so that their histogram
    over ``mask`` is the reference's: unchanged when they are already alike."""
    m1, s1 = cv2.meanStdDev(reference, mask=mask)
    m2, s2 = cv2.meanStdDev(image, mask=mask)
    ratio = float(s2[0, 0]) / max(float(s1[0, 0]), 1e-6)
    if abs(float(m1[0, 0] - m2[0, 0])) <= GREY_MEAN_DIFF and (
        1.0 / GREY_SPREAD_RATIO <= ratio <= GREY_SPREAD_RATIO
    ):
        return image
    h1 = cv2.calcHist([reference], [0], mask, [256], [0, 256]).ravel()
    h2 = cv2.calcHist([image], [0], mask, [256], [0, 256]).ravel()
    c1 = np.cumsum(h1) / max(float(h1.sum()), 1.0)
    c2 = np.cumsum(h2) / max(float(h2.sum()), 1.0)
    lut = np.clip(np.searchsorted(c1, c2, side="left"), 0, 255).astype(np.uint8)
    return np.asarray(cv2.LUT(image, lut), np.uint8)


def track_plane_corners(
    camera: Camera,
    reference: NDArray[np.uint8],
    points: NDArray[np.float64],
    gray: NDArray[np.uint8],
    predicted: NDArray[np.float64],
    *,
    near_px: float | None,
    H: NDArray[np.float64] | None,
    levels: int,
    window: int,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Corners ``points`` ``(N, 2)`` of the ``reference`` view of a plane tracked by pyramidal
    Lucas-Kanade into ``gray`` from ``predicted`` (px); returns where they are and which were
    tracked (found, with a small residual, predicted in view, within ``near_px`` of the
    prediction).

    ``H`` (normalised, reference to current) is the plane's predicted motion. When it turns,
    scales or shears the view (:func:`~cableref.vision.homography.needs_warp`), ``gray`` is
    warped into the reference's geometry first and the tracked points carried back through ``H``:
    Lucas-Kanade models a window that only shifts (on real pairs of 30 deg viewpoint or 2.3x
    zoom the unwarped tracks were biased by pixels, the pose's residuals 3.8-4.7 px RMS). The
    grey levels are matched to the reference's first when the light changed
    (:func:`match_grey`)."""
    p0 = points.astype(np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.005)
    warp = H is not None and needs_warp(camera, H)
    if warp:
        target = warp_to_reference(camera, np.asarray(H), gray)
        target = match_grey(reference, target, (target > 0).astype(np.uint8))
        guess = p0.copy()
    else:
        target = match_grey(reference, gray, None) if levels > 0 else gray
        guess = predicted.astype(np.float32).reshape(-1, 1, 2)
    p1, st, err = cv2.calcOpticalFlowPyrLK(
        reference,
        target,
        p0,
        guess,
        winSize=(window, window),
        maxLevel=levels,
        criteria=crit,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    q = p1.reshape(-1, 2).astype(np.float64)
    cur = plane_transfer(camera, np.asarray(H), q) if warp else q
    e = err.reshape(-1)
    ok = (st.reshape(-1) == 1) & np.isfinite(e) & np.all(np.isfinite(cur), axis=1)
    if ok.any():
        ok &= e <= max(3.0 * float(np.median(e[ok])), 1.0)  # mean grey difference per pixel
    h, w = gray.shape
    m = 0.5 * window
    ok &= (predicted[:, 0] >= m) & (predicted[:, 0] < w - m)
    ok &= (predicted[:, 1] >= m) & (predicted[:, 1] < h - m)
    if near_px is not None:
        ok &= np.linalg.norm(cur - predicted, axis=1) < near_px
    return cur, ok


__all__ = [
    "MAX_MOTION_FRACTION",
    "MIN_CONTRAST_FRACTION",
    "MAX_ASYMMETRY",
    "MIN_RING_FRACTION",
    "Track",
    "asymmetry",
    "match_grey",
    "max_rms_px",
    "region",
    "square_contrast",
    "start_track",
    "track_corners",
    "track_plane_corners",
]
