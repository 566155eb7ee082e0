"""Which views a calibration still needs: ROS ``camera_calibration``'s coverage, and stillness.

Every view of the board is summarised, as ROS's ``camera_calibration`` does it, by four numbers
in [0, 1] (:func:`view_params`):

- ``x``, ``y``: where the board's corners are on average, over the span that a board of that size
  can reach (so a large board is not punished for having little room to move);
- ``size``: the square root of the fraction of the image the board's outer corners enclose;
- ``skew``: how far the angle at one outer corner is from a right angle (twice the difference
  in radians, capped at 1): the board is tilted against the image plane.

A view is *new* when its parameters differ from every view taken so far by more than
``min_distance`` (0.2, ROS's threshold) in the sum of absolute differences. The *coverage* of each
parameter is the span the views reach over ROS's ranges (0.7, 0.7, 0.4, 0.5); small sizes and
skews are not rewarded, so size and skew count from 0. Coverage is complete when all four reach 1.

A view is taken only when the board is *still*: the corners of the last ``frames`` detections
moved by no more than ``tolerance_px`` (:class:`Stillness`), so that motion blur and a rolling
shutter do not enter the calibration.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cableref.vision.pattern import Corners, Pattern

#: ROS camera_calibration's ranges for x, y, size and skew (calibrator.py, ``param_ranges``).
PARAM_RANGES = (0.7, 0.7, 0.4, 0.5)
PARAM_NAMES = ("x", "y", "size", "skew")
#: ROS camera_calibration's novelty threshold (``is_good_sample``).
MIN_DISTANCE = 0.2


def _outside_corners(corners: Corners, pattern: Pattern) -> NDArray[np.float64] | None:
    """The image points of the four outermost corners (board frame (0,0), (c,0), (c,r), (0,r))
    present in the view, or None if any is missing (a partly seen ChArUco board)."""
    cols, rows = pattern.cols, pattern.rows
    wanted = [0, cols - 1, cols * rows - 1, (rows - 1) * cols]
    index = {int(i): k for k, i in enumerate(corners.ids)}
    if any(w not in index for w in wanted):
        return None
    return np.asarray([corners.image_points[index[w]] for w in wanted], dtype=np.float64)


def _angle(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]) -> float:
    ab, cb = a - b, c - b
    cos = float(np.dot(ab, cb) / (np.linalg.norm(ab) * np.linalg.norm(cb)))
    return math.acos(max(-1.0, min(1.0, cos)))


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float(a[0] * b[1] - a[1] * b[0])  # np.cross of 2-D vectors is deprecated in NumPy 2


def view_params(
    corners: Corners, pattern: Pattern, image_size: tuple[int, int]
) -> tuple[float, float, float, float] | None:
    """``(x, y, size, skew)`` of one view, as ROS computes them; None when the outer corners are
    not all seen (ChArUco), since size and skew need them."""
    quad = _outside_corners(corners, pattern)
    if quad is None:
        return None
    w, h = image_size
    ul, ur, dr, dl = quad
    # shoelace area of the outer quadrilateral
    area = 0.5 * abs(_cross(ur - ul, dr - ul) + _cross(dr - ul, dl - ul))
    border = math.sqrt(area)
    xs, ys = corners.image_points[:, 0], corners.image_points[:, 1]
    px = min(1.0, max(0.0, (float(np.mean(xs)) - border / 2) / max(w - border, 1.0)))
    py = min(1.0, max(0.0, (float(np.mean(ys)) - border / 2) / max(h - border, 1.0)))
    size = math.sqrt(area / (w * h))
    skew = min(1.0, 2.0 * abs(math.pi / 2 - _angle(ul, ur, dr)))
    return px, py, size, skew


def param_distance(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return float(sum(abs(x - y) for x, y in zip(a, b, strict=True)))


@dataclass
class Coverage:
    """The parameters of the views taken so far, and what they cover."""

    min_distance: float = MIN_DISTANCE
    params: list[tuple[float, float, float, float]] = field(default_factory=list)

    def distance(self, p: tuple[float, float, float, float]) -> float:
        """How far ``p`` is from the nearest view taken (inf when none is)."""
        return min((param_distance(p, q) for q in self.params), default=math.inf)

    def is_new(self, p: tuple[float, float, float, float]) -> bool:
        return self.distance(p) > self.min_distance

    def add(self, p: tuple[float, float, float, float]) -> None:
        self.params.append(p)

    def progress(self) -> tuple[float, float, float, float]:
        """Per parameter, the span covered over ROS's range, in [0, 1]."""
        if not self.params:
            return (0.0, 0.0, 0.0, 0.0)
        arr = np.asarray(self.params)
        lo = arr.min(axis=0)
        hi = arr.max(axis=0)
        lo[2:] = 0.0  # ROS: "don't reward small size or skew"
        out = [min(float(h - low) / r, 1.0) for low, h, r in zip(lo, hi, PARAM_RANGES, strict=True)]
        return out[0], out[1], out[2], out[3]

    @property
    def complete(self) -> bool:
        return bool(self.params) and all(v >= 1.0 for v in self.progress())


class Stillness:
    """Whether the board has been still over the last ``frames`` detections.

    Still means: every corner seen in all of them stayed within ``tolerance_px`` of where it is
    in the newest one, and at least ``min_shared`` corners are shared. A frame without the board
    starts the count again.
    """

    def __init__(self, frames: int = 3, tolerance_px: float = 0.5, min_shared: int = 4) -> None:
        self.frames = max(1, int(frames))
        self.tolerance_px = float(tolerance_px)
        self.min_shared = min_shared
        self._recent: deque[Corners] = deque(maxlen=self.frames)
        self.motion_px = math.inf

    def reset(self) -> None:
        self._recent.clear()
        self.motion_px = math.inf

    def push(self, corners: Corners | None) -> bool:
        """Add the newest detection (None: board not found); True when the board is still."""
        if corners is None:
            self.reset()
            return False
        self._recent.append(corners)
        if len(self._recent) < self.frames:
            self.motion_px = math.inf
            return False
        newest = self._recent[-1]
        motion = 0.0
        for old in list(self._recent)[:-1]:
            motion = max(motion, corner_motion(old, newest, self.min_shared))
        self.motion_px = motion
        return motion <= self.tolerance_px


def corner_motion(a: Corners, b: Corners, min_shared: int = 4) -> float:
    """The largest distance a corner seen in both ``a`` and ``b`` moved (px); inf when fewer than
    ``min_shared`` corners are in both."""
    where = {int(i): k for k, i in enumerate(b.ids)}
    pairs = [(k, where[int(i)]) for k, i in enumerate(a.ids) if int(i) in where]
    if len(pairs) < min_shared:
        return math.inf
    pa = a.image_points[[p[0] for p in pairs]]
    pb = b.image_points[[p[1] for p in pairs]]
    return float(np.max(np.linalg.norm(pa - pb, axis=1)))
