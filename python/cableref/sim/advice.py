"""Which pattern to print for a camera at a distance (``cableref pattern suggest``), from the pose
sensor's repeatability *measured* on frames rendered with that camera.

For every candidate (a chessboard 9x6, the same for the SB detector, an AprilTag 36h11 grid 4x3,
a ChArUco board 6x4), the largest size that fits the sheet (with its quiet zone) and about 70 % of
the camera's view at the distance is tried: frames at a fixed pose (the distance, tilted 8 and
-5 deg) as a stream, and frames at random poses (tilts up to 20 deg, any roll, the distance
+-10 %), with the image quality given (noise, blur, JPEG). A candidate is refused when the
camera cannot resolve it: its smallest printed feature (a square, a tag's or a marker's cell)
under 2 px, or the pattern missed or wrong (over 5 mm or 1 deg off) in more than one frame in
ten. Of the others, the one with the steadiest angles wins (the paper's strategy stalls on the
camera's angle noise; the position noise follows from it with the lever arm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from cableref.base.errors import VisionError
from cableref.sim.render import _finish, render
from cableref.vision import Camera, Pattern, PoseSensor
from cableref.vision.printing import FOOTER_MM, PRINTER_MARGIN_MM, SCALE_BAR_MM, parse_sheet

#: The smallest printed feature a camera resolves (px): a tag's cell, a square, a marker's cell.
MIN_FEATURE_PX = 2.0
#: The largest share of frames a usable pattern may miss (or get wrong).
MAX_MISS_FRACTION = 0.1
#: How much of the view (width and height) the pattern may fill at the distance.
VIEW_FILL = 0.7
WRONG_MM, WRONG_DEG = 5.0, 1.0


@dataclass
class Advice:
    """One candidate as measured: found and wrong frames, the spread at the fixed pose (1 sigma,
    the mean of the components) and the smallest feature's size in pixels; ``refused`` says why
    the camera cannot use it (None: usable)."""

    spec: str
    feature_px: float
    frames: int = 0
    found: int = 0
    wrong: int = 0
    sigma_mm: float = math.nan
    sigma_deg: float = math.nan
    refused: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "spec": self.spec,
            "feature_px": round(self.feature_px, 2),
            "frames": self.frames,
            "found": self.found,
            "wrong": self.wrong,
            "sigma_mm": None if math.isnan(self.sigma_mm) else self.sigma_mm,
            "sigma_deg": None if math.isnan(self.sigma_deg) else self.sigma_deg,
            "refused": self.refused,
        }


def _floor_mm(v: float, step: float = 0.5) -> float:
    return math.floor(v / step) * step


def candidates(camera: Camera, distance_m: float, sheet: str = "A4") -> list[str]:
    """The candidates' specs, each as large as the sheet and the view allow."""
    _name, sw, sh = parse_sheet(sheet)
    pw = max(sw, sh) - 2 * PRINTER_MARGIN_MM  # landscape
    ph = min(sw, sh) - 2 * PRINTER_MARGIN_MM - FOOTER_MM
    w, h = camera.image_size
    vw = VIEW_FILL * w / camera.fx * distance_m * 1000.0
    vh = VIEW_FILL * h / camera.fy * distance_m * 1000.0

    def fit(nx: float, ny: float, qx: float, qy: float) -> float:
        # the largest unit with nx x ny units in view and (nx + qx) x (ny + qy) on the sheet
        return min(pw / (nx + qx), ph / (ny + qy), vw / nx, vh / ny)

    s = _floor_mm(fit(10, 7, 2, 2))
    t = _floor_mm(fit(4.9, 3.6, 0.6, 0.6))  # 4x3 tags, gaps of 0.3 tags, the gap around
    c = _floor_mm(fit(6, 4, 1, 1))
    gap = _floor_mm(0.3 * t)
    return [
        f"chessboard:9x6:{s:g}",
        f"chessboard-sb:9x6:{s:g}",
        f"apriltag-grid:4x3:{t:g}:{gap:g}",
        f"charuco:6x4:{c:g}:{_floor_mm(0.75 * c):g}:DICT_4X4_50",
    ]


def feature_px(camera: Camera, pattern: Pattern, distance_m: float) -> float:
    """The pattern's smallest printed feature at the distance, in pixels (head-on)."""
    if pattern.kind == "charuco":
        d = pattern.charuco_board.getDictionary()
        size = min(float(pattern.marker or 0.0) / (int(d.markerSize) + 2), pattern.square)
    else:
        size = pattern.texel_unit if pattern.kind == "apriltag-grid" else pattern.square
    return 0.5 * (camera.fx + camera.fy) * size / distance_m


def _pose(pattern: Pattern, tx: float, ty: float, roll: float, dist: float) -> np.ndarray:
    r = (
        cv2.Rodrigues(np.radians([tx, 0.0, 0.0]))[0]
        @ cv2.Rodrigues(np.radians([0.0, ty, 0.0]))[0]
        @ cv2.Rodrigues(np.radians([0.0, 0.0, roll]))[0]
    )
    T = np.eye(4)
    T[:3, :3] = r
    T[:3, 3] = np.array([0.0, 0.0, dist]) - r @ np.array([*pattern.centre, 0.0])
    return T


def measure(
    camera: Camera,
    spec: str,
    distance_m: float,
    *,
    frames: int = 12,
    noise_std: float = 1.5,
    blur_px: float = 1.5,
    jpeg_quality: int | None = 85,
    seed: int = 0,
) -> Advice:
    """One candidate, measured on rendered frames (see the module's docstring)."""
    pat = Pattern.parse(spec)
    if pat.kind == "scene":
        raise VisionError("--pattern: a scene is no printed pattern; suggest a board")
    px = feature_px(camera, pat, distance_m)
    adv = Advice(pat.canonical_spec, px)
    if px < MIN_FEATURE_PX:
        adv.refused = (
            f"its smallest feature is {px:.1f} px at {distance_m:g} m (at least "
            f"{MIN_FEATURE_PX:g} px needed)"
        )
        return adv
    rng = np.random.default_rng(seed)
    fixed = _pose(pat, 8.0, -5.0, 3.0, distance_m)
    sensor = PoseSensor(camera, pat)
    poses = []
    # the fixed pose rendered once; each frame its own noise and JPEG, as a camera's
    clean = render(pat, camera, fixed, blur_px=blur_px).astype(np.float32)
    for _ in range(frames):
        m = sensor.measure(_finish(clean, 0.0, noise_std, jpeg_quality, rng))
        adv.frames += 1
        if m is None:
            continue
        adv.found += 1
        if _wrong(m.T_cw, fixed):
            adv.wrong += 1
            continue
        poses.append(np.r_[m.T_cw[:3, 3] * 1000.0, cv2.Rodrigues(m.T_cw[:3, :3])[0].reshape(3)])
    for _ in range(frames):
        T = _pose(
            pat,
            float(rng.uniform(-20, 20)),
            float(rng.uniform(-20, 20)),
            float(rng.uniform(-180, 180)),
            distance_m * float(rng.uniform(0.9, 1.1)),
        )
        img = render(
            pat,
            camera,
            T,
            blur_px=blur_px,
            noise_std=noise_std,
            jpeg_quality=jpeg_quality,
            rng=rng,
        )
        m = PoseSensor(camera, pat, tracking=False).measure(img)
        adv.frames += 1
        if m is None:
            continue
        adv.found += 1
        if _wrong(m.T_cw, T):
            adv.wrong += 1
    if len(poses) > 2:
        p = np.array(poses)
        adv.sigma_mm = float(np.mean(np.std(p[:, :3], axis=0)))
        adv.sigma_deg = float(np.degrees(np.mean(np.std(p[:, 3:], axis=0))))
    missed = adv.frames - adv.found + adv.wrong
    if missed > MAX_MISS_FRACTION * adv.frames:
        adv.refused = (
            f"found in {adv.found - adv.wrong} of {adv.frames} rendered frames at {distance_m:g} m "
            f"(smallest feature {px:.1f} px)"
        )
    return adv


def _wrong(T: np.ndarray, T_true: np.ndarray) -> bool:
    d = np.max(np.abs(T[:3, 3] - T_true[:3, 3])) * 1000.0
    ang = np.degrees(np.linalg.norm(cv2.Rodrigues(T[:3, :3] @ T_true[:3, :3].T)[0]))
    return bool(d > WRONG_MM or ang > WRONG_DEG)


def best(advice: list[Advice]) -> Advice | None:
    """The usable candidate with the steadiest angles, or None."""
    ok = [a for a in advice if a.refused is None and not math.isnan(a.sigma_deg)]
    return min(ok, key=lambda a: a.sigma_deg) if ok else None


def check_distance(camera: Camera, distance_m: float) -> None:
    """A distance the sensor can work at: positive, finite, at most 100 m."""
    if not (math.isfinite(distance_m) and 0.05 <= distance_m <= 100.0):
        raise VisionError(f"--distance-m: must be 0.05 to 100 m, got {distance_m:g}")
    w = camera.image_size[0] / camera.fx * distance_m * 1000.0
    if w < SCALE_BAR_MM * 0.2:
        raise VisionError(
            f"--distance-m: at {distance_m:g} m the view is {w:.0f} mm wide, too close for a board"
        )


__all__ = ["Advice", "best", "candidates", "check_distance", "feature_px", "measure"]
