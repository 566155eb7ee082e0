"""A simulated calibration session: a board held still at poses in front of a camera, moved
between them, as a person does it for ROS's ``camera_calibration`` or ``cableref calibrate
--source``.

:class:`BoardSweep` is a :class:`~cableref.camera.FrameSource` (``cableref calibrate --source
sim``) and an ``MjpegServer`` callback (:meth:`BoardSweep.image`). The motion is indexed by frame
number, not by time, so a run is the same however fast it is consumed: ``hold_frames`` frames
still at each station, then ``move_frames`` frames of motion to the next one; after the last
station it starts again.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import CameraError, VisionError
from cableref.camera.base import Frame
from cableref.sim.camera_presets import PAPER_INTRINSICS
from cableref.sim.render import render
from cableref.vision.camera_model import Camera
from cableref.vision.pattern import Pattern

F64 = NDArray[np.float64]


def sim_camera() -> Camera:
    """The camera of ``--source sim``: the paper preset's 640 x 480 camera with its cheap lens
    (distortion to recover, small frames that render fast)."""
    return Camera(**PAPER_INTRINSICS)


def _rot(axis: int, deg: float) -> F64:
    v = np.zeros(3)
    v[axis] = math.radians(deg)
    return np.asarray(cv2.Rodrigues(v)[0], dtype=np.float64)


def _visible(camera: Camera, pattern: Pattern, T: F64, margin_px: float) -> bool:
    """All inner corners in the image, ``margin_px`` from the edges (the white border too)."""
    x0, y0, x1, y1 = pattern.extent
    outline = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
    pts = np.vstack([pattern.object_points, outline])
    pc = pts @ T[:3, :3].T + T[:3, 3]
    if np.any(pc[:, 2] <= 0.05):
        return False
    uv = camera.project(pc)
    w, h = camera.image_size
    return bool(
        np.all(uv[:, 0] > margin_px)
        and np.all(uv[:, 0] < w - margin_px)
        and np.all(uv[:, 1] > margin_px)
        and np.all(uv[:, 1] < h - margin_px)
    )


def station_poses(camera: Camera, pattern: Pattern, margin_px: float = 12.0) -> list[F64]:
    """Poses ``T_cw`` that cover the image as ROS's coverage asks (x, y, size, skew): the board
    near and far, across the image, tilted by up to 35 deg about both image axes, each fully in
    view. The board's centre is put on the ray through a chosen pixel at a chosen depth."""
    w, h = camera.image_size
    centre = np.array([*pattern.centre, 0.0])
    # the depth at which the board spans about 45 % of the image width
    extent = pattern.extent[2] - pattern.extent[0]
    d_mid = camera.fx * extent / (0.45 * w)
    plan: list[tuple[float, float, float, float, float]] = []  # (u, v, depth, tilt_x, tilt_y)
    # Across the image, tilted (a calibration needs tilted views to separate the focal length
    # from the distance), then the other way round a little nearer, then near the centre.
    for depth, sign in ((1.0, 1.0), (0.8, -1.0)):
        for v in (0.25, 0.5, 0.75):
            for u in (0.2, 0.5, 0.8):
                tx = sign * (30.0 * (2 * v - 1) or 20.0)
                ty = sign * (-30.0 * (2 * u - 1) or 20.0)
                plan.append((u, v, depth, tx, ty))
    plan += [(0.5, 0.5, 0.55, 0.0, 0.0), (0.5, 0.5, 0.6, 15.0, -10.0), (0.5, 0.5, 0.9, 40, 30)]
    poses: list[F64] = []
    K_inv = np.linalg.inv(camera.camera_matrix)
    for u, v, depth, tx, ty in plan:
        ray = K_inv @ np.array([u * w, v * h, 1.0])
        R = _rot(0, tx) @ _rot(1, ty) @ _rot(2, 180.0)  # printed side towards the camera
        for shrink in np.linspace(1.0, 0.0, 6):  # pull towards the image centre until in view
            r = ray * shrink + np.array([0.0, 0.0, 1.0]) * (1 - shrink)
            for scale in (1.0, 1.15, 1.3, 1.5):
                T = np.eye(4)
                T[:3, :3] = R
                T[:3, 3] = r / r[2] * depth * d_mid * scale - R @ centre
                if _visible(camera, pattern, T, margin_px):
                    break
            else:
                continue
            poses.append(T)
            break
    if len(poses) < 6:
        raise VisionError(f"sim: the board {pattern} does not fit the simulated camera's view")
    return poses


def _interpolate(a: F64, b: F64, s: float) -> F64:
    dR = a[:3, :3].T @ b[:3, :3]
    rvec = np.asarray(cv2.Rodrigues(dR)[0], dtype=np.float64).reshape(3)
    T = np.eye(4)
    T[:3, :3] = a[:3, :3] @ cv2.Rodrigues(rvec * s)[0]
    T[:3, 3] = (1 - s) * a[:3, 3] + s * b[:3, 3]
    return T


class BoardSweep:
    """Frames of ``pattern`` moving in front of ``camera``: still at each of ``poses``
    (default :func:`station_poses`) for ``hold_frames`` frames, moving ``move_frames`` frames."""

    def __init__(
        self,
        pattern: Pattern | str,
        camera: Camera | None = None,
        *,
        poses: list[F64] | None = None,
        hold_frames: int = 10,
        move_frames: int = 6,
        noise_std: float = 2.0,
        blur_px: float = 0.7,
        fps: float = 30.0,
        seed: int = 0,
    ) -> None:
        self.pattern = Pattern.parse(pattern) if isinstance(pattern, str) else pattern
        self.camera = camera if camera is not None else sim_camera()
        self.poses = poses if poses is not None else station_poses(self.camera, self.pattern)
        if hold_frames < 1 or move_frames < 0:
            raise VisionError("sim: hold_frames must be >= 1 and move_frames >= 0")
        self.hold_frames, self.move_frames = int(hold_frames), int(move_frames)
        self.noise_std, self.blur_px, self.fps = float(noise_std), float(blur_px), float(fps)
        self._rng = np.random.default_rng(seed)
        self._seq = 0
        self._closed = False
        self._cache: tuple[int, NDArray[np.float32]] | None = None
        # one texture resolution for every frame (see render()'s texels_per_square)
        depth = float(np.median([np.linalg.norm(T[:3, 3]) for T in self.poses]))
        footprint = depth / (0.5 * (self.camera.fx + self.camera.fy)) / 2
        self._texels = max(4, round(self.pattern.texel_unit / footprint))

    @property
    def period(self) -> int:
        return len(self.poses) * (self.hold_frames + self.move_frames)

    def pose_at(self, seq: int) -> tuple[F64, int | None]:
        """``T_cw`` of frame ``seq`` (1, 2, ...), and the station index while still there."""
        k = (seq - 1) % self.period
        i, r = divmod(k, self.hold_frames + self.move_frames)
        if r < self.hold_frames:
            return self.poses[i], i
        s = (r - self.hold_frames + 1) / (self.move_frames + 1)
        return _interpolate(self.poses[i], self.poses[(i + 1) % len(self.poses)], s), None

    def image(self, seq: int) -> NDArray[np.uint8]:
        """The grayscale frame ``seq`` (an ``MjpegServer`` callback)."""
        T, station = self.pose_at(seq)
        if station is not None and self._cache is not None and self._cache[0] == station:
            clean = self._cache[1]
        else:
            clean = render(
                self.pattern, self.camera, T, blur_px=self.blur_px, texels_per_square=self._texels
            ).astype(np.float32)
            if station is not None:
                self._cache = (station, clean)
        noisy = clean + self._rng.normal(0.0, self.noise_std, clean.shape).astype(np.float32)
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)

    # ---- FrameSource -----------------------------------------------------------------------

    def latest(self, timeout: float = 5.0) -> Frame:
        if self._closed:
            raise CameraError("sim board: source is closed")
        self._seq += 1
        return Frame.from_gray(self.image(self._seq), self._seq, self._seq / self.fps)

    def stats(self) -> dict[str, Any]:
        return {"fps": self.fps, "frames": self._seq, "stations": len(self.poses)}

    def close(self) -> None:
        self._closed = True

    def __enter__(self) -> BoardSweep:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
