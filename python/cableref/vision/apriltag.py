"""Grids of AprilTags (``apriltag-grid``), detected with OpenCV's own ``cv2.aruco`` AprilTag
dictionaries (no other native library).

The board frame: the outer corner of tag 0's black border (its top-left, as printed) is the
origin, x runs along a row of tags, y down the columns, ``z = x cross y`` into the board (away
from a camera that sees its printed side), as for the chessboard. Tag ``i`` (row-major, ids from
0) has its top-left corner at ``(c (T + G), r (T + G))``, ``T`` the tag's side (its black border
included), ``G`` the gap between tags; its four corners are points ``4 i`` to ``4 i + 3`` in
ArUco's order (top-left, top-right, bottom-right, bottom-left). OpenCV's ``GridBoard`` uses the
same frame.

What a tag detector gets wrong, each handled here (and measured in ``benches/bench_targets.py``):

- **Pixel convention.** The AprilTag quad fit (``CORNER_REFINE_APRILTAG``) puts the corners
  half a pixel off OpenCV's convention (pixel centres at integer coordinates: 0.48 px measured on
  rendered frames) and costs 4 to 5x the detection; it is not used. The detector's rough quads
  are refined by :func:`refine_quads`, in OpenCV's convention (``cornerSubPix`` would be biased:
  a tag's corner is an L, not an X).
- **Lens distortion.** Tag detectors fit straight lines to the borders; with a distorted lens the
  borders are curved, and a large tag's corners (so its pose's depth) are biased. With a camera,
  the rough quads are undistorted (the same camera matrix), the sides fitted as straight lines of
  that distortion-free view from profiles read in the image itself (no image is remapped), and
  the corners distorted back into the image, where the PnP (with the camera's distortion) runs
  as for any board.
- **One pose for the grid.** A single small tag's pose flips between its two planar solutions
  from frame to frame; every corner of every tag found goes into one PnP, and fewer than two
  tags is no pose (``min_tags``).
- **Ids.** A decoded id that is not on the board (a stray tag, a misread) is dropped.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from cableref.vision.camera_model import Camera
    from cableref.vision.pattern import Corners, Pattern

#: The AprilTag families of ``cv2.aruco``; a grid may use any, 36h11 is the default (the most
#: distinct codes: the fewest misreads).
APRILTAG_DICTS = (
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
)
DEFAULT_DICT = "DICT_APRILTAG_36h11"


@functools.lru_cache(maxsize=8)
def dictionary(name: str) -> Any:
    """The predefined ``cv2.aruco`` dictionary ``name``."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def dictionary_size(name: str) -> int:
    """How many tags the dictionary ``name`` has."""
    return int(dictionary(name).bytesList.shape[0])


def cells_per_side(name: str) -> int:
    """The cells along a tag's side, its black border included (8 for 36h11)."""
    return int(dictionary(name).markerSize) + 2


@functools.lru_cache(maxsize=1024)
def tag_bits(name: str, tag_id: int) -> NDArray[np.bool_]:
    """The tag's cells, ``(n, n)`` True where black, row 0 at its top (as printed)."""
    n = cells_per_side(name)
    img = cv2.aruco.generateImageMarker(dictionary(name), int(tag_id), n)
    return np.asarray(img, dtype=np.uint8) < 128


def tag_origin(pattern: Pattern, tag_id: int) -> tuple[float, float]:
    """Board coordinates (m) of tag ``tag_id``'s top-left corner."""
    pitch = pattern.square + float(pattern.gap or 0.0)
    r, c = divmod(int(tag_id), pattern.cols)
    return c * pitch, r * pitch


def black_cells(pattern: Pattern) -> NDArray[np.float64]:
    """Every black cell of the grid as a rectangle ``[x0, y0, x1, y1]`` in the board frame (m),
    ``(N, 4)``: what is printed and what the simulator renders."""
    name = pattern.dictionary or DEFAULT_DICT
    n = cells_per_side(name)
    cell = pattern.square / n
    out = []
    for tag in range(pattern.cols * pattern.rows):
        ox, oy = tag_origin(pattern, tag)
        rr, cc = np.nonzero(tag_bits(name, tag))
        x0 = ox + cc * cell
        y0 = oy + rr * cell
        out.append(np.column_stack([x0, y0, x0 + cell, y0 + cell]))
    return np.vstack(out)


def object_points(pattern: Pattern) -> NDArray[np.float64]:
    """The corners of every tag in the board frame, ``(4 cols rows, 3)`` m, point ``4 i + k``
    corner ``k`` of tag ``i``."""
    s = pattern.square
    quad = np.array([[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]])
    pts = np.zeros((4 * pattern.cols * pattern.rows, 3))
    for tag in range(pattern.cols * pattern.rows):
        pts[4 * tag : 4 * tag + 4, :2] = quad + np.array(tag_origin(pattern, tag))
    return pts


def _parameters() -> Any:
    p = cv2.aruco.DetectorParameters()
    # The detector's own quads, refined by refine_quads: its AprilTag refinement costs 4 to 5x
    # the detection and puts the corners half a pixel off OpenCV's convention.
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    return p


@functools.lru_cache(maxsize=8)
def _detector(name: str) -> Any:
    return cv2.aruco.ArucoDetector(dictionary(name), _parameters())


def undistort_points(camera: Camera, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pixels of the image as a distortion-free camera with the same camera matrix sees them."""
    k = camera.camera_matrix
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    src = np.asarray(pts, dtype=np.float64).reshape(-1, 1, 2)
    und = cv2.undistortPoints(src, k, camera.dist_coeffs, None, None, k, crit)
    return np.asarray(und, dtype=np.float64).reshape(-1, 2)


def distort_points(camera: Camera, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pixels of the distortion-free view (same camera matrix) back in the camera's image."""
    k = camera.camera_matrix
    y = (pts[:, 1] - k[1, 2]) / k[1, 1]
    x = (pts[:, 0] - k[0, 2] - k[0, 1] * y) / k[0, 0]
    rays = np.column_stack([x, y, np.ones_like(x)])
    img, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k, camera.dist_coeffs)
    return np.asarray(img, dtype=np.float64).reshape(-1, 2)


#: Where along a tag's side the edge is sampled (fractions of the side, away from the corners,
#: where the blur rounds the border), and how many samples.
_EDGE_SPAN = (0.12, 0.88)
_EDGE_SAMPLES = 24
#: The profile across an edge: this fraction of a cell either side, in steps of a quarter pixel.
_PROFILE_CELLS = 0.8
_STEP_PX = 0.25
#: The least contrast (grey levels) of a profile across a tag's border.
_MIN_EDGE_CONTRAST = 20.0


def _sample_profiles(
    gray: NDArray[np.uint8],
    base: NDArray[np.float64],
    normal: NDArray[np.float64],
    offs: NDArray[np.float64],
    camera: Camera | None,
) -> NDArray[np.float64]:
    """Grey values at ``base + o normal`` for every offset ``o`` (``base``, ``normal`` in the
    distortion-free view), read in the camera's image: with a camera, each base point and its
    normal are mapped into the image, the profile locally affine around it."""
    shape = base.shape[:-1]
    b = base.reshape(-1, 2)
    nv = normal.reshape(-1, 2)
    if camera is not None:
        both = distort_points(camera, np.vstack([b, b + nv]))
        b, nv = both[: len(b)], both[len(b) :] - both[: len(b)]
    pts = b[:, None, :] + offs[None, :, None] * nv[:, None, :]
    flat = pts.astype(np.float32)  # a profile a row (remap wants fewer than 32767 of each)
    prof = cv2.remap(
        gray,
        np.ascontiguousarray(flat[..., 0]),
        np.ascontiguousarray(flat[..., 1]),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return np.asarray(prof, dtype=np.float64).reshape(*shape, offs.size)


def _crossings(prof: NDArray[np.float64], offs: NDArray[np.float64]) -> tuple[Any, Any]:
    """Where each profile (black side first) crosses the middle of its own black and white
    levels, as an offset, and whether it has the contrast of a tag's border."""
    quarter = max(2, offs.size // 4)
    dark = np.median(prof[..., :quarter], axis=-1)
    light = np.median(prof[..., -quarter:], axis=-1)
    mid = 0.5 * (dark + light)
    above = prof > mid[..., None]
    first = np.argmax(above, axis=-1)
    ok = (light - dark > _MIN_EDGE_CONTRAST) & (first > 0) & above.any(axis=-1)
    i1 = np.clip(first, 1, offs.size - 1)
    p0 = np.take_along_axis(prof, (i1 - 1)[..., None], axis=-1)[..., 0]
    p1 = np.take_along_axis(prof, i1[..., None], axis=-1)[..., 0]
    step = np.where(p1 - p0 == 0, 1.0, p1 - p0)
    frac = np.clip((mid - p0) / step, 0.0, 1.0)
    return offs[0] + (i1 - 1 + frac) * (offs[1] - offs[0]), ok


def _fit_lines(edge: NDArray[np.float64], ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Lines ``(a, b, c)`` (``a x + b y + c = 0``, unit normal) fitted by total least squares to
    the edge points ``(..., S, 2)`` where ``ok``; NaN for fewer than half the points."""
    w = ok.astype(np.float64)
    cnt = w.sum(axis=-1)
    c = (edge * w[..., None]).sum(axis=-2) / np.maximum(cnt, 1.0)[..., None]
    d = (edge - c[..., None, :]) * np.sqrt(w)[..., None]
    sxx = (d[..., 0] ** 2).sum(-1)
    syy = (d[..., 1] ** 2).sum(-1)
    sxy = (d[..., 0] * d[..., 1]).sum(-1)
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # the line's direction
    a, b = -np.sin(theta), np.cos(theta)
    lines = np.stack([a, b, -(a * c[..., 0] + b * c[..., 1])], axis=-1)
    lines[cnt < edge.shape[-2] // 2] = np.nan
    return lines


def refine_quads(
    gray: NDArray[np.uint8],
    quads: NDArray[np.float64],
    cells: int,
    camera: Camera | None = None,
) -> NDArray[np.float64]:
    """The tags' corners as the intersections of their four border lines, each fitted to
    sub-pixel edge points: ``quads (n, 4, 2)`` in, the same out (NaN where a side has too few
    edge points or the corner moved too far), both in the distortion-free view of ``camera``
    (the image's own pixels without one).

    Along each side, profiles across the edge are sampled (bilinear) from the black border inside
    to the white outside; the edge is where a profile crosses the middle of its own black and
    white levels, which blur and the pixel grid leave in place (``cornerSubPix`` on a tag's
    corner does not: its window sees one black square, whose corner the blur rounds, and the
    result moves inwards, 0.4 px at 1.5 px of blur). The profiles run along straight lines of
    the distortion-free view, read in the distorted image, so the sides are straight and the
    corners where they meet are right for a tag of any size. ``cornerSubPix`` at 0.2 px RMS, this
    fit at 0.015 px on the same rendered frames (``benches/bench_targets.py``)."""
    q = np.asarray(quads, dtype=np.float64)
    a, b = q, np.roll(q, -1, axis=1)  # side k runs from corner k to k + 1 (clockwise on screen)
    side = np.linalg.norm(b - a, axis=2)
    along = (b - a) / np.maximum(side[..., None], 1e-9)
    normal = np.stack([along[..., 1], -along[..., 0]], axis=-1)  # outward (image y down)
    half = max(_PROFILE_CELLS * float(np.median(side)) / cells, 1.5)
    offs = np.arange(-half, half + 1e-9, _STEP_PX)
    ts = np.linspace(*_EDGE_SPAN, _EDGE_SAMPLES)
    base = a[:, :, None, :] + ts[None, None, :, None] * (b - a)[:, :, None, :]
    nrm = np.broadcast_to(normal[:, :, None, :], base.shape)
    prof = _sample_profiles(gray, base, nrm, offs, camera)
    d, ok = _crossings(prof, offs)
    lines = _fit_lines(base + d[..., None] * nrm, ok)
    x = np.cross(np.roll(lines, 1, axis=1), lines)  # corner k: side k - 1 meets side k
    with np.errstate(invalid="ignore", divide="ignore"):
        out = x[..., :2] / x[..., 2:3]
    far = ~(np.linalg.norm(out - q, axis=2) <= 0.5 * half + 1.0)
    out[far] = np.nan
    return np.asarray(out, dtype=np.float64)


def detect_grid(
    pattern: Pattern,
    gray: NDArray[np.uint8],
    camera: Camera | None = None,
    *,
    min_tags: int = 2,
    refine: bool = True,
) -> Corners | None:
    """The grid's tag corners in ``gray``, in the board frame, or None when fewer than
    ``min_tags`` of its tags are found. With ``camera`` the detector's quads are undistorted and
    each tag's sides fitted as straight lines of the distortion-free view (:func:`refine_quads`),
    the corners returned in the image; without one (calibration) the sides are fitted in the
    image. ``refine`` False: the detector's own corners."""
    from cableref.vision.pattern import Corners

    name = pattern.dictionary or DEFAULT_DICT
    quads, ids, _rejected = _detector(name).detectMarkers(gray)
    if ids is None or len(ids) == 0:
        return None
    ids = ids.reshape(-1).astype(np.int64)
    q = np.asarray(quads, dtype=np.float64).reshape(-1, 4, 2)
    on_board = ids < pattern.cols * pattern.rows
    ids, q = ids[on_board], q[on_board]
    # a tag seen twice (a reflection, a misread) is ambiguous: drop every copy
    uniq, counts = np.unique(ids, return_counts=True)
    keep = np.isin(ids, uniq[counts == 1])
    ids, q = ids[keep], q[keep]
    if len(ids) < max(1, min_tags):
        return None
    order = np.argsort(ids)
    ids, q = ids[order], q[order]
    if refine:
        cam = camera if camera is not None and bool(np.any(camera.dist_coeffs != 0)) else None
        und = q if cam is None else undistort_points(cam, q.reshape(-1, 2)).reshape(q.shape)
        r = refine_quads(gray, und, cells_per_side(name), cam)
        good = np.all(np.isfinite(r), axis=(1, 2))
        ids, r = ids[good], r[good]
        if len(ids) < max(1, min_tags):
            return None
        q = r if cam is None else distort_points(cam, r.reshape(-1, 2)).reshape(r.shape)
    corner_ids = (4 * ids[:, None] + np.arange(4)[None, :]).reshape(-1)
    return Corners(
        np.ascontiguousarray(q.reshape(-1, 2)), pattern.object_points[corner_ids].copy(), corner_ids
    )


__all__ = [
    "APRILTAG_DICTS",
    "DEFAULT_DICT",
    "black_cells",
    "cells_per_side",
    "detect_grid",
    "dictionary",
    "dictionary_size",
    "distort_points",
    "object_points",
    "refine_quads",
    "tag_bits",
    "undistort_points",
]
