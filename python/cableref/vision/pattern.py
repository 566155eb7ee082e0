"""Calibration patterns (chessboard, ChArUco), their board frame and corner detection.

One board frame for every pattern and every image: inner corner ``(i, j)`` lies at
``(i*s, j*s, 0)`` (``s`` the square size, in metres), the board has ``(cols+1) x (rows+1)``
squares, the square spanning ``x in [-s, 0], y in [-s, 0]`` is black, and ``z = x cross y``
(pointing into the board, away from a camera that sees its printed side).

OpenCV's chessboard detectors may return the corners in reverse order (the classic detector flips
with the view, the SB detector reverses consistently). :func:`Pattern.detect` resolves the order
from the square colours, so that a board seen upside down gives the same physical frame. That is
possible only if the board is not symmetric under a half turn, i.e. ``cols + rows`` is odd (one
even and one odd number of squares); other chessboards are refused.

For ChArUco boards the marker ids fix the frame; it is OpenCV's board frame shifted by ``(s, s)``
so that its origin is the first inner corner (OpenCV puts it at the board's outer corner).

``chessboard-sb`` is a chessboard found by the sector-based detector (``findChessboardCornersSB``),
the same board and frame; ``apriltag-grid`` a grid of AprilTags (:mod:`cableref.vision.apriltag`),
whose frame has its origin at tag 0's outer corner.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.domain import SCENE_FEATURES, PatternKind, SceneFeatures
from cableref.base.errors import VisionError
from cableref.vision import apriltag
from cableref.vision._image import as_gray

if TYPE_CHECKING:
    from cableref.vision.camera_model import Camera

Detector = Literal["classic", "sb", "charuco", "apriltag"]

_SPEC_HELP = (
    "expected 'chessboard:COLSxROWS:SQUARE_MM' (inner corners, e.g. 'chessboard:9x6:26.1'), "
    "'charuco:SQUARES_XxSQUARES_Y:SQUARE_MM:MARKER_MM:DICT' "
    "(e.g. 'charuco:5x7:40:20:DICT_6X6_250'), 'chessboard-sb:COLSxROWS:SQUARE_MM' (the "
    "sector-based detector), 'apriltag-grid:COLSxROWS:TAG_MM:GAP_MM[:DICT]' (tags, e.g. "
    "'apriltag-grid:4x3:50:15', DICT_APRILTAG_36h11 by default) or "
    "'scene[:FEATURES[:DISTANCE_MM]]' "
    "(a textured plane in view, e.g. 'scene' or 'scene:orb:400')"
)

CLASSIC_FLAGS = (
    cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
)
SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.0001)


#: The most corners or squares along one side of a board: printed boards have tens; a count of
#: 100000 would allocate its object points (100000 x 100000 x 3 floats) before failing.
MAX_BOARD_SIDE = 200


def _check_size(spec: str, a: int, b: int) -> None:
    if a > MAX_BOARD_SIDE or b > MAX_BOARD_SIDE:
        raise VisionError(f"pattern {spec!r}: at most {MAX_BOARD_SIDE} along a side, got {a}x{b}")


@dataclass(frozen=True)
class Corners:
    """Corners found in one image: ``image_points (N, 2)`` px, ``object_points (N, 3)`` m."""

    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]
    ids: NDArray[np.int64]

    @property
    def n(self) -> int:
        return int(self.ids.shape[0])


def _parse_int_pair(text: str, what: str, spec: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise VisionError(f"pattern {spec!r}: {what} {text!r} is not of the form NxM; {_SPEC_HELP}")
    return int(m.group(1)), int(m.group(2))


#: The largest square or marker of a board (mm): a 10 m square is no printed pattern.
MAX_SQUARE_MM = 10_000.0
#: The largest distance of a scene's plane (mm): a kilometre, far beyond any camera's use here.
MAX_DISTANCE_MM = 1_000_000.0


def _parse_mm(text: str, what: str, spec: str, max_mm: float = MAX_SQUARE_MM) -> float:
    try:
        v = float(text)
    except ValueError:
        raise VisionError(f"pattern {spec!r}: {what} {text!r} is not a number (mm)") from None
    if not np.isfinite(v) or v <= 0:
        raise VisionError(f"pattern {spec!r}: {what} must be a positive size in mm, got {text!r}")
    if v > max_mm:
        raise VisionError(f"pattern {spec!r}: {what} must be at most {max_mm:g} mm, got {text!r}")
    return v


def _parse_chessboard(spec: str, parts: list[str], kind: str) -> Pattern:
    if len(parts) != 3:
        raise VisionError(
            f"pattern {spec!r}: a chessboard needs 3 fields, got {len(parts)}; {_SPEC_HELP}"
        )
    cols, rows = _parse_int_pair(parts[1], "corner count", spec)
    if cols < 2 or rows < 2:
        raise VisionError(f"pattern {spec!r}: need at least 2x2 inner corners")
    _check_size(spec, cols, rows)
    if (cols + rows) % 2 == 0:
        raise VisionError(
            f"pattern {spec!r}: a {cols}x{rows} chessboard looks the same after a half "
            "turn, so its frame is ambiguous; use one even and one odd number of inner "
            "corners (e.g. 9x6)"
        )
    square = _parse_mm(parts[2], "square size", spec) / 1000.0
    det: Detector | None = "sb" if kind == "chessboard-sb" else None
    return Pattern("chessboard", cols, rows, square, None, None, spec.strip(), detector=det)


def _parse_apriltag_grid(spec: str, parts: list[str]) -> Pattern:
    if len(parts) not in (4, 5):
        raise VisionError(
            f"pattern {spec!r}: an AprilTag grid needs 4 or 5 fields, got {len(parts)}; "
            f"{_SPEC_HELP}"
        )
    cols, rows = _parse_int_pair(parts[1], "tag count", spec)
    if cols < 1 or rows < 1 or cols * rows < 2:
        raise VisionError(
            f"pattern {spec!r}: need at least 2 tags (one tag's pose flips between its two "
            "planar solutions)"
        )
    _check_size(spec, cols, rows)
    tag = _parse_mm(parts[2], "tag size", spec) / 1000.0
    gap = _parse_mm(parts[3], "gap", spec) / 1000.0
    name = _apriltag_dict(spec, parts[4]) if len(parts) > 4 else apriltag.DEFAULT_DICT
    cell = tag / apriltag.cells_per_side(name)
    if gap < cell:
        raise VisionError(
            f"pattern {spec!r}: the gap ({parts[3]} mm) must be at least one tag cell "
            f"({cell * 1000:g} mm): a tag needs white around its black border"
        )
    need, have = cols * rows, apriltag.dictionary_size(name)
    if need > have:
        raise VisionError(f"pattern {spec!r}: {cols}x{rows} tags, but {name} has only {have}")
    return Pattern("apriltag-grid", cols, rows, tag, None, name, spec.strip(), gap=gap)


def _apriltag_dict(spec: str, text: str) -> str:
    for name in apriltag.APRILTAG_DICTS:
        if name.upper() == text.strip().upper():
            return name
    raise VisionError(
        f"pattern {spec!r}: unknown AprilTag dictionary {text!r}; known: "
        + ", ".join(apriltag.APRILTAG_DICTS)
    )


def _dictionary_size(name: str) -> int:
    """How many markers the predefined ArUco dictionary ``name`` has."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    return int(d.bytesList.shape[0])


@dataclass(frozen=True)
class Pattern:
    """A calibration pattern. Build it with :meth:`parse`; sizes are stored in metres.

    ``cols`` and ``rows`` count inner corners along the board's x and y axes (tags, for an
    AprilTag grid: then ``square`` is a tag's side, its black border included, and ``gap`` the
    white between two tags). ``detector`` is the chessboard's detector when the spec names one
    (``chessboard-sb``: ``"sb"``), else None (the kind's own).

    ``scene`` is no printed pattern but a planar textured surface in view (a facade panel, a
    bracket plate, a wall), measured by :class:`cableref.vision.scene.SceneSensor` against a
    reference view: ``features`` names the local features matched (``orb`` by default,
    ``akaze``, ``sift``), ``distance`` the plane's distance from the camera at the reference
    view (m) when the user gives it (else the target recording measures it with a probe move).
    A scene has no corners, so ``cols = rows = 0`` and ``square = 0``.
    """

    kind: PatternKind
    cols: int
    rows: int
    square: float
    marker: float | None = None
    dictionary: str | None = None
    spec: str = field(default="", compare=False)
    features: SceneFeatures | None = None
    distance: float | None = None
    gap: float | None = None
    detector: Detector | None = None

    @classmethod
    def parse(cls, spec: str) -> Pattern:
        """Parse ``"chessboard:9x6:26.1"`` or ``"charuco:5x7:40:20:DICT_6X6_250"``."""
        if not isinstance(spec, str) or not spec.strip():
            raise VisionError(f"pattern spec is empty; {_SPEC_HELP}")
        parts = [p.strip() for p in spec.strip().split(":")]
        kind = parts[0].lower()
        if kind == "apriltag-grid":
            return _parse_apriltag_grid(spec, parts)
        if kind in ("chessboard", "chessboard-sb"):
            return _parse_chessboard(spec, parts, kind)
        if kind == "charuco":
            if len(parts) != 5:
                raise VisionError(
                    f"pattern {spec!r}: a ChArUco board needs 5 fields, got {len(parts)}; "
                    f"{_SPEC_HELP}"
                )
            sx, sy = _parse_int_pair(parts[1], "square count", spec)
            if sx < 3 or sy < 3:
                raise VisionError(f"pattern {spec!r}: need at least 3x3 squares")
            _check_size(spec, sx, sy)
            square = _parse_mm(parts[2], "square size", spec) / 1000.0
            marker = _parse_mm(parts[3], "marker size", spec) / 1000.0
            if marker >= square:
                raise VisionError(
                    f"pattern {spec!r}: marker size ({parts[3]} mm) must be smaller than the "
                    f"square size ({parts[2]} mm)"
                )
            dictionary = parts[4].upper()
            if not dictionary.startswith("DICT_") or not hasattr(cv2.aruco, dictionary):
                known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
                raise VisionError(
                    f"pattern {spec!r}: unknown ArUco dictionary {parts[4]!r}; known: "
                    + ", ".join(known)
                )
            need, have = (sx * sy) // 2, _dictionary_size(dictionary)
            if need > have:
                raise VisionError(
                    f"pattern {spec!r}: a {sx}x{sy} ChArUco board needs {need} markers, "
                    f"{dictionary} has {have}; use a larger dictionary or fewer squares"
                )
            return cls("charuco", sx - 1, sy - 1, square, marker, dictionary, spec.strip())
        if kind == "scene":
            if len(parts) > 3:
                raise VisionError(
                    f"pattern {spec!r}: a scene has at most 3 fields, got {len(parts)}; "
                    f"{_SPEC_HELP}"
                )
            feat = parts[1].lower() if len(parts) > 1 and parts[1] else "orb"
            if feat not in SCENE_FEATURES:
                raise VisionError(
                    f"pattern {spec!r}: unknown features {parts[1]!r}; known: "
                    + ", ".join(SCENE_FEATURES)
                )
            dist = (
                _parse_mm(parts[2], "plane distance", spec, MAX_DISTANCE_MM) / 1000.0
                if len(parts) > 2
                else None
            )
            return cls(
                "scene", 0, 0, 0.0, None, None, spec.strip(), cast(SceneFeatures, feat), dist
            )
        raise VisionError(f"pattern {spec!r}: unknown pattern type {parts[0]!r}; {_SPEC_HELP}")

    def __str__(self) -> str:
        return self.spec or self.canonical_spec

    @property
    def canonical_spec(self) -> str:
        if self.kind == "scene":
            d = "" if self.distance is None else f":{self.distance * 1000:g}"
            return f"scene:{self.features}{d}"
        s = f"{self.square * 1000:g}"
        if self.kind == "chessboard":
            name = "chessboard-sb" if self.detector == "sb" else "chessboard"
            return f"{name}:{self.cols}x{self.rows}:{s}"
        if self.kind == "apriltag-grid":
            gap = f"{(self.gap or 0.0) * 1000:g}"
            return f"apriltag-grid:{self.cols}x{self.rows}:{s}:{gap}:{self.dictionary}"
        assert self.marker is not None
        return (
            f"charuco:{self.cols + 1}x{self.rows + 1}:{s}:{self.marker * 1000:g}:{self.dictionary}"
        )

    @property
    def n_corners(self) -> int:
        if self.kind == "apriltag-grid":
            return 4 * self.cols * self.rows
        return self.cols * self.rows

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """The printed pattern's rectangle ``(x0, y0, x1, y1)`` in the board frame (m), without
        its quiet zone: a board's squares, a grid's tags."""
        if self.kind == "apriltag-grid":
            pitch = self.square + (self.gap or 0.0)
            return (
                0.0,
                0.0,
                self.cols * pitch - (self.gap or 0.0),
                self.rows * pitch - (self.gap or 0.0),
            )
        s = self.square
        return (-s, -s, self.cols * s, self.rows * s)

    @property
    def centre(self) -> tuple[float, float]:
        """The middle of :attr:`extent` (m, board frame)."""
        x0, y0, x1, y1 = self.extent
        return 0.5 * (x0 + x1), 0.5 * (y0 + y1)

    @property
    def quiet_zone(self) -> float:
        """The white margin (m) the pattern needs around :attr:`extent`: one square for a
        chessboard (the classic detector needs the outer squares' white edge), half a square for
        a ChArUco board, the larger of the gap and two tag cells for a grid."""
        if self.kind == "apriltag-grid":
            name = self.dictionary or apriltag.DEFAULT_DICT
            return max(self.gap or 0.0, 2.0 * self.square / apriltag.cells_per_side(name))
        if self.kind == "charuco":
            return 0.5 * self.square
        return self.square

    @property
    def texel_unit(self) -> float:
        """The pattern's smallest printed length (m), what a texture's resolution counts in: a
        square, or a tag's cell."""
        if self.kind == "apriltag-grid":
            return self.square / apriltag.cells_per_side(self.dictionary or apriltag.DEFAULT_DICT)
        return self.square

    @property
    def squares(self) -> tuple[int, int]:
        """Number of squares along x and y."""
        return self.cols + 1, self.rows + 1

    @cached_property
    def object_points(self) -> NDArray[np.float64]:
        """All inner corners in the board frame, ``(cols*rows, 3)`` m, index ``i + j*cols``
        (an AprilTag grid: every tag's corners, :func:`cableref.vision.apriltag.object_points`)."""
        if self.kind == "apriltag-grid":
            return apriltag.object_points(self)
        jj, ii = np.mgrid[0 : self.rows, 0 : self.cols]
        pts = np.zeros((self.rows * self.cols, 3))
        pts[:, 0] = ii.ravel() * self.square
        pts[:, 1] = jj.ravel() * self.square
        return pts

    @cached_property
    def charuco_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (ChArUco patterns only)."""
        if self.kind != "charuco":
            raise VisionError(f"pattern {self}: not a ChArUco board")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary or ""))
        return cv2.aruco.CharucoBoard(self.squares, self.square, float(self.marker or 0.0), d)

    @cached_property
    def _charuco_detector(self) -> Any:
        return cv2.aruco.CharucoDetector(self.charuco_board)

    def detect(
        self,
        image: object,
        *,
        detector: Detector | None = None,
        subpix_window: int | None = None,
        min_corners: int = 6,
        camera: Camera | None = None,
    ) -> Corners | None:
        """Find the pattern's corners in a grayscale image, in the board frame; None if absent.

        ``detector``: ``"classic"`` (findChessboardCorners + cornerSubPix, the default for
        chessboards), ``"sb"`` (findChessboardCornersSB with ACCURACY) or ``"charuco"`` (implied by
        a ChArUco pattern). ``subpix_window`` is cornerSubPix's half window (``11`` means 11x11 in
        OpenCV's terms); None picks it from the corner spacing. ``camera``: the calibrated camera
        the image comes from, for a detector that must see the image undistorted (AprilTags);
        None for an uncalibrated one (calibration).
        """
        gray = as_gray(image)
        if self.kind == "scene":
            raise VisionError(
                f"pattern {self}: a scene has no corners to detect; measure it with a SceneSensor "
                "against a reference view"
            )
        if self.kind == "charuco":
            if detector not in (None, "charuco"):
                raise VisionError(f"pattern {self}: detector {detector!r} is for chessboards")
            return self._detect_charuco(gray, subpix_window, min_corners)
        if self.kind == "apriltag-grid":
            if detector not in (None, "apriltag"):
                raise VisionError(f"pattern {self}: detector {detector!r} is for chessboards")
            return apriltag.detect_grid(self, gray, camera)
        det = detector or self.detector or "classic"
        if det == "classic":
            found, pts = cv2.findChessboardCorners(
                gray, (self.cols, self.rows), flags=CLASSIC_FLAGS
            )
            if not found or pts is None:
                return None
            win = subpix_window or auto_subpix_window(pts.reshape(self.rows, self.cols, 2))
            pts = cv2.cornerSubPix(gray, pts, (win, win), (-1, -1), SUBPIX_CRITERIA)
        elif det == "sb":
            found, pts = cv2.findChessboardCornersSB(gray, (self.cols, self.rows), flags=SB_FLAGS)
            if not found or pts is None:
                return None
        else:
            raise VisionError(
                f"detector {det!r} is not one of 'classic', 'sb' (chessboards) or 'charuco'"
            )
        grid = orient_grid(gray, pts.reshape(self.rows, self.cols, 2).astype(np.float64))
        if grid is None:
            return None
        return Corners(
            grid.reshape(-1, 2).copy(),
            self.object_points.copy(),
            np.arange(self.n_corners, dtype=np.int64),
        )

    def _detect_charuco(
        self, gray: NDArray[np.uint8], subpix_window: int | None, min_corners: int
    ) -> Corners | None:
        cc, ci, _mc, _mi = self._charuco_detector.detectBoard(gray)
        if cc is None or ci is None or len(cc) < max(4, min_corners):
            return None
        # The interpolated corners refined once more, with a window that stays inside the white
        # margin between a corner and its markers (a window that reaches a marker's edge pulls
        # the corner towards it: 0.16 mm of bias at 500 mm on a 7x5 board, against 0.06 mm for
        # OpenCV's own detector; benches/bench_charuco.py).
        assert self.marker is not None
        win = subpix_window or _charuco_window(
            cc.reshape(-1, 2).astype(np.float64), self.square, self.marker
        )
        cc = cv2.cornerSubPix(gray, cc.astype(np.float32), (win, win), (-1, -1), SUBPIX_CRITERIA)
        ids = ci.reshape(-1).astype(np.int64)
        obj = np.asarray(self.charuco_board.getChessboardCorners(), dtype=np.float64)[ids]
        obj = obj - np.array([self.square, self.square, 0.0])
        return Corners(cc.reshape(-1, 2).astype(np.float64), obj, ids)


def _charuco_window(points: NDArray[np.float64], square: float, marker: float) -> int:
    """cornerSubPix half window for ChArUco corners: the white margin between a corner and the
    markers beside it (``(square - marker) / 2`` of the median nearest-neighbour distance, px),
    within 2 to 11 px; one pixel less when that margin is 8 px or more.

    As measured (benches/bench_charuco.py): a wide window that reaches the markers' edges pulls
    the corners (the default camera's 7x5 board, margin 11 px: 0.16 mm of bias at 11 px, 0.06 mm
    at 10); a narrow one is dominated by noise instead, and the last pixel helps (the paper
    camera, noise 6 and JPEG 40, margins of 6-7 px: 0.40 against 0.48 mm RMS on a 6x4 board)."""
    if len(points) < 2:
        return 2
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    spacing = float(np.median(d.min(axis=1)))
    margin = math.floor(0.5 * (square - marker) / square * spacing)
    return int(np.clip(margin - 1 if margin >= 8 else margin, 2, 11))


def corner_spacing(grid: NDArray[Any]) -> float:
    """The smallest distance between neighbouring corners of a ``(rows, cols, 2)`` grid (px)."""
    g = np.asarray(grid, dtype=np.float64)
    dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
    return float(min(np.min(dx), np.min(dy)))


def auto_subpix_window(grid: NDArray[Any]) -> int:
    """cornerSubPix half window from the corner spacing: about a third of it, within 3 to 11 px."""
    return int(np.clip(round(corner_spacing(grid) / 3.0), 3, 11))


def sample_grey(gray: NDArray[np.uint8], pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """The mean of 5 pixels (a point and its 4 neighbours) around each point, clamped to the
    image."""
    h, w = gray.shape
    out = np.zeros(len(pts))
    for dx, dy in ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)):
        x = np.clip(np.rint(pts[:, 0]).astype(np.int64) + dx, 0, w - 1)
        y = np.clip(np.rint(pts[:, 1]).astype(np.int64) + dy, 0, h - 1)
        out += gray[y, x]
    return out / 5.0


def orient_grid(
    gray: NDArray[np.uint8], grid: NDArray[np.float64], min_contrast: float = 10.0
) -> NDArray[np.float64] | None:
    """Reorder a ``(rows, cols, 2)`` corner grid into the board frame, or None if unsure.

    Of the four index flips, keep those whose x and y axes make a right-handed frame with z away
    from the camera, then the one whose square ``(0, 0)`` (between corners (0,0) and (1,1)) and
    its diagonal neighbours are black.
    """
    rows, cols = grid.shape[:2]
    best: NDArray[np.float64] | None = None
    best_score = 0.0
    jj, ii = np.mgrid[0 : rows - 1, 0 : cols - 1]
    even = ((ii + jj) % 2 == 0).ravel()
    for cand in (grid, grid[:, ::-1], grid[::-1, :], grid[::-1, ::-1]):
        dx = np.mean(cand[:, 1:] - cand[:, :-1], axis=(0, 1))
        dy = np.mean(cand[1:, :] - cand[:-1, :], axis=(0, 1))
        if dx[0] * dy[1] - dx[1] * dy[0] <= 0:  # image y points down: z must point away
            continue
        centres = 0.25 * (cand[:-1, :-1] + cand[1:, :-1] + cand[:-1, 1:] + cand[1:, 1:])
        vals = sample_grey(gray, centres.reshape(-1, 2))
        score = float(np.mean(vals[~even]) - np.mean(vals[even]))  # white minus black
        if score > best_score:
            best, best_score = cand, score
    if best is None or best_score < min_contrast:
        return None
    return np.ascontiguousarray(best)
