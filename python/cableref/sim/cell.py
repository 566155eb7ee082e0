"""The simulated cell: a "true" robot that differs from the nominal model, a controller that
commands lengths from the nominal IK, and a camera that renders what the true platform shows.

The ground truth (the true platform pose) plays the part of the paper's laser tracker: the
procedure never sees it; the demo compares against it.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from cableref.base.arrays import F64, pose6
from cableref.base.clock import Clock, sleep_until
from cableref.base.domain import HaltResult
from cableref.base.errors import CameraError, ProcedureError
from cableref.camera.base import Frame
from cableref.robot import Robot
from cableref.robot.rotation import euler_from_matrix, matrix_from_euler
from cableref.robot.trajectory import Trajectory
from cableref.sim.config import SimSetup
from cableref.sim.plant import PhysicalPlant, Ringing, displaced
from cableref.sim.render import render, render_texture
from cableref.sim.texture import scene_texture

#: The simulated scene's texture: one facade for every seed (the seeds vary the cell and noise).
SCENE_TEXTURE_SEED = 0


def pose_matrix(pose: ArrayLike) -> F64:
    """``T_OP`` (4 x 4) of a pose ``[x, y, z, a, b, c]``."""
    x = pose6(pose)
    T = np.eye(4)
    T[:3, :3] = matrix_from_euler(x[3:])
    T[:3, 3] = x[:3]
    return T


def pose_of_matrix(T: Any) -> F64:
    T = np.asarray(T, dtype=np.float64)
    return np.asarray(np.r_[T[:3, 3], euler_from_matrix(T[:3, :3])], dtype=np.float64)


def pose_difference(x: ArrayLike, x_ref: ArrayLike) -> tuple[F64, F64]:
    """Eq. 16's error: position ``x - x_ref`` (m) and the Euler triplet of ``R R_ref^T`` (rad)."""
    a, b = pose6(x), pose6(x_ref)
    dR = matrix_from_euler(a[3:]) @ matrix_from_euler(b[3:]).T
    return a[:3] - b[:3], euler_from_matrix(dR)


def perturbed_robot(
    nominal: Robot, rng: np.random.Generator, anchor_sigma_m: float, radius_sigma_m: float
) -> Robot:
    """The true robot: anchors and pulley radii off by Gaussian errors."""
    d = nominal.to_dict()
    m = nominal.n_cables
    d["base"] = d["base"] + rng.normal(0.0, anchor_sigma_m, (m, 3))
    radius = d["pulley_radius"]
    d["pulley_radius"] = np.where(
        radius > 0, np.maximum(radius + rng.normal(0.0, radius_sigma_m, m), 0.0), 0.0
    )
    d["name"] = f"{nominal.name} (true)"
    return Robot.from_dict(d)


class TruePlant:
    """Where the platform really goes for commanded (unstretched) cable lengths.

    The geometric length of cable i is ``l_i (1 + strain) + offset_i``: elastic stretch
    proportional to length, and offsets that make the home drift (creep, slipped drums). The
    platform settles at the least-squares pose of the true robot for those lengths (equal cable
    stiffness, quasi-static), warm-started from where it was.
    """

    def __init__(
        self, true_robot: Robot, offsets_m: ArrayLike, strain: float, pose: ArrayLike
    ) -> None:
        self.robot = true_robot
        self.offsets = np.array(offsets_m, dtype=np.float64)
        self.strain = float(strain)
        self.pose = pose6(pose).copy()
        self.lengths = np.zeros(true_robot.n_cables)
        self.cycles = 0

    def geometric(self, lengths: ArrayLike) -> F64:
        return np.asarray(lengths, dtype=np.float64) * (1.0 + self.strain) + self.offsets

    def pose_for(self, lengths: ArrayLike, guess: ArrayLike | None = None) -> F64:
        g = self.pose if guess is None else guess
        return self.robot.fk(self.geometric(lengths), g, max_residual=0.05)

    def command_lengths(self, lengths: ArrayLike) -> None:
        """One controller cycle: the drives reach ``lengths``; the platform follows."""
        self.lengths = np.array(lengths, dtype=np.float64)
        self.pose = self.pose_for(self.lengths)
        self.cycles += 1

    def actual_lengths(self) -> F64:
        return self.lengths.copy()


#: Lever arm (m) that turns the vibration's position amplitude into an angle (rad per m).
VIBRATION_LEVER_M = 0.5


def vibration_offset(
    dt: float, direction: F64, amplitude_m: float, hz: float, decay_s: float
) -> F64:
    """The decaying oscillation ``A exp(-dt / decay) sin(2 pi f dt)`` along a 6-vector direction
    (position m, Euler rad; angles get ``A / VIBRATION_LEVER_M``); exactly zero once the envelope is
    below 0.1 um (so that a settled pose renders from the cache again)."""
    env = amplitude_m * math.exp(-dt / decay_s) if dt >= 0 else 0.0
    d = np.r_[direction[:3], direction[3:] * VIBRATION_LEVER_M]
    n = float(np.linalg.norm(d))
    if env < 1e-7 or n == 0.0:
        return np.zeros(6)
    s = env * math.sin(2.0 * math.pi * hz * dt) / n
    return np.asarray(np.r_[d[:3] * s, d[3:] * (s / VIBRATION_LEVER_M)], dtype=np.float64)


class PoseHistory:
    """The true pose over time (piecewise constant), for a camera that lags behind.

    ``vibration = (amplitude_m, hz, decay_s)``: what :meth:`at` returns oscillates about the
    stored pose after every change of it (the end of a move: elastic cables ring), along the last
    change; the stored poses (the ground truth) do not.
    """

    def __init__(
        self, t0: float, pose: ArrayLike, vibration: tuple[float, float, float] = (0.0, 3.0, 0.15)
    ) -> None:
        self.t: list[float] = [t0]
        self.poses: list[F64] = [pose6(pose).copy()]
        self.vibration = vibration
        #: per entry: when the pose last changed (by more than 0.1 um or urad), and by how much
        self.moved: list[tuple[float, F64]] = [(-math.inf, np.zeros(6))]
        #: a physical plant's own vibration after the last move: (its end, the ringing)
        self.ring: tuple[float, Ringing] | None = None

    def add(self, t: float, pose: ArrayLike) -> None:
        if t < self.t[-1]:
            raise ValueError("history must grow in time")
        x = pose6(pose).copy()
        step = x - self.poses[-1]
        self.moved.append((t, step) if np.abs(step).max() > 1e-7 else self.moved[-1])
        self.t.append(t)
        self.poses.append(x)
        if len(self.t) > 20000:  # keep memory bounded on long runs
            del self.t[:10000], self.poses[:10000], self.moved[:10000]

    def at(self, t: float) -> F64:
        k = max(bisect.bisect_right(self.t, t) - 1, 0)
        if self.ring is not None and t >= self.ring[0]:
            e = self.ring[1].offset(t - self.ring[0])
            if e is not None:
                return displaced(self.poses[k], e)
        amplitude, hz, decay = self.vibration
        if amplitude <= 0:
            return self.poses[k]
        t_moved, step = self.moved[k]
        return self.poses[k] + vibration_offset(t - t_moved, step, amplitude, hz, decay)


class SimController:
    """The controller interface in process: nominal IK, true plant, virtual or real clock."""

    def __init__(
        self,
        robot: Robot,
        plant: TruePlant | PhysicalPlant,
        clock: Clock,
        history: PoseHistory,
        commanded: ArrayLike,
        history_dt: float = 0.05,
    ) -> None:
        self._robot = robot
        self.plant = plant
        self.clock = clock
        self.history = history
        self._commanded = pose6(commanded).copy()
        self._busy_until = clock.now()
        self.history_dt = history_dt
        self.moves = 0
        self.halted = False

    @property
    def robot(self) -> Robot:
        return self._robot

    def commanded_pose(self) -> F64:
        return self._commanded.copy()

    def move_along(self, trajectory: Trajectory) -> None:
        if not self.is_idle():
            raise ProcedureError("controller busy: a move is still running")
        if not np.allclose(trajectory.start, self._commanded, atol=1e-9):
            raise ProcedureError("trajectory does not start at the commanded pose")
        trajectory.check(0.001)  # every 1 ms sample within the limits, before anything moves
        t0 = self.clock.now()
        T = trajectory.duration
        # running from here on, as a PLC's move once latched: a halt during the samples below
        # (a Ctrl-C) stops a move that has begun
        self._busy_until = t0 + T
        n = max(1, math.ceil(T / self.history_dt))
        for k in range(1, n + 1):
            t = min(k * self.history_dt, T)
            self.plant.command_lengths(trajectory.at(t).lengths)
            self.history.add(t0 + t, self.plant.pose)
        if isinstance(self.plant, PhysicalPlant):
            ring = self.plant.ringing(trajectory)
            self.history.ring = None if ring is None else (t0 + T, ring)
        self._commanded = pose6(trajectory.end).copy()
        self._busy_until = t0 + T
        self.moves += 1
        self.halted = False

    def wait_idle(self, timeout_s: float) -> None:
        left = self._busy_until - self.clock.now()
        if left > timeout_s:
            self.clock.sleep(timeout_s)
            raise ProcedureError(f"controller: move not finished within {timeout_s} s")
        sleep_until(self.clock, self._busy_until)

    def halt(self) -> HaltResult:
        """Stop now: in process the stop is immediate, so a running move's halt is
        acknowledged at once; at rest nothing needed stopping."""
        moving = not self.is_idle()
        self._busy_until = self.clock.now()
        self.halted = True
        return "acknowledged" if moving else "not_needed"

    def is_idle(self) -> bool:
        return self.clock.now() >= self._busy_until - 1e-12


class SimCamera:
    """A :class:`~cableref.camera.FrameSource` rendering the pattern from the true pose.

    Frames come at ``fps`` on the cell's clock and show the scene ``delay_s`` earlier (the paper's
    wireless delay), stamped with their capture time unless ``[sim] capture_stamps = false``
    (then ``Frame.captured`` is None, as with most USB and IP cameras). The noise-free image of
    one pose is rendered once and cached; each frame adds its own noise and goes through JPEG, as
    a real camera's would.
    """

    def __init__(self, cell: SimCell) -> None:
        self.cell = cell
        cfg = cell.config.sim
        self.fps = cfg.fps
        self.delay = cfg.delay_s
        self.stamps = cfg.capture_stamps
        self.noise = cfg.noise_std
        self.quality = cfg.jpeg_quality
        self.jitter_px = cfg.jitter_px
        self.jitter_roll_deg = cfg.jitter_roll_deg
        self._jitter_rng = np.random.default_rng(int(cfg.seed) + 54321)
        self._seq = 0
        self._last_t = -math.inf
        self._cache_key: bytes | None = None
        self._cache_img: np.ndarray | None = None
        self.occluded = False
        self.frames = 0
        self._k: int | None = None
        cv2.setRNGSeed(int(cfg.seed) + 12345)  # cv2.randn draws from the global RNG

    def _clean(self, pose: F64) -> np.ndarray:
        key = np.round(pose, 12).tobytes() + bytes([self.occluded])
        if key != self._cache_key:
            T_cw = self.cell.T_cw_true(pose)
            if self.cell.config.pattern.kind == "scene":
                img = self._scene(T_cw)
            else:
                img = self._board(T_cw)
            if self.occluded:
                img[:, :] = 110
            self._cache_key, self._cache_img = key, img.astype(np.float32)
        assert self._cache_img is not None
        return self._cache_img

    def _scene(self, T_cw: F64) -> np.ndarray:
        """The textured plane of a ``scene`` pattern (:mod:`cableref.sim.texture`) where the
        board would be: z = 0 of the part frame, the same camera model and blur."""
        return render_texture(
            scene_texture(SCENE_TEXTURE_SEED),
            self.cell.config.camera,
            T_cw,
            blur_px=self.cell.config.sim.blur_px,
        )

    def _board(self, T_cw: F64) -> np.ndarray:
        return render(
            self.cell.config.pattern,
            self.cell.config.camera,
            T_cw,
            blur_px=self.cell.config.sim.blur_px,
            texels_per_square=self._texels(T_cw),
            occlusion=self.cell.config.sim.occlusion_fraction,
        )

    def _texels(self, T_cw: F64) -> int:
        # One texture resolution for the whole run (from the first view, about one texel per
        # subsample of the default 2 x 2 supersampling): see render()'s texels_per_square.
        if self._k is None:
            cam = self.cell.config.camera
            depth = float(np.linalg.norm(T_cw[:3, 3]))
            footprint = depth / (0.5 * (cam.fx + cam.fy)) / 2
            self._k = max(4, round(self.cell.config.pattern.texel_unit / footprint))
        return self._k

    def latest(self, timeout: float = 5.0) -> Frame:
        clock = self.cell.clock
        now = clock.now()
        t_f = math.floor(max(now, self._last_t) * self.fps + 1e-9) / self.fps + 1.0 / self.fps
        if t_f - now > timeout:
            clock.sleep(timeout)
            raise CameraError(f"sim camera: no frame within {timeout} s")
        sleep_until(clock, t_f)
        self._last_t = t_f
        pose = self.cell.history.at(t_f - self.delay)
        img = self._clean(pose).copy()
        if self.cell.config.sim.occluder_width > 0:
            self._occlude(img, t_f - self.delay)
        if self.jitter_px > 0 or self.jitter_roll_deg > 0:
            img = self._wobble(img)
        if self.noise > 0:
            noise = np.empty(img.shape, np.float32)
            cv2.randn(noise, np.array([0.0]), np.array([self.noise]))
            img += noise
        gray = np.clip(img, 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise CameraError("sim camera: JPEG encoding failed")
        jpeg = buf.tobytes()
        dec = np.asarray(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE), dtype=np.uint8)
        self._seq += 1
        self.frames += 1
        captured = t_f - self.delay if self.stamps else None
        return Frame.from_gray(dec, self._seq, t_f, jpeg, captured=captured)

    def _occlude(self, img: np.ndarray, t: float) -> None:
        """A moving occluder between the camera and the scene (someone walking past): a dark
        vertical bar ``occluder_width`` of the image wide, crossing it left to right every
        ``occluder_period_s`` (it enters and leaves the image), drawn in place."""
        cfg = self.cell.config.sim
        w = img.shape[1]
        bar = cfg.occluder_width * w
        phase = (t / cfg.occluder_period_s) % 1.0
        x0 = -bar + phase * (w + bar)
        a, b = max(0, int(round(x0))), min(w, int(round(x0 + bar)))
        if b > a:
            img[:, a:b] = 60.0

    def _wobble(self, img: np.ndarray) -> np.ndarray:
        """The frame moved by a random sub-pixel shift and roll about the principal point."""
        dx, dy = self._jitter_rng.normal(0.0, self.jitter_px, 2)
        roll = float(self._jitter_rng.normal(0.0, self.jitter_roll_deg))
        cam = self.cell.config.camera
        k = cam.camera_matrix
        M = cv2.getRotationMatrix2D((float(k[0, 2]), float(k[1, 2])), roll, 1.0)
        M[:, 2] += (dx, dy)
        return np.asarray(
            cv2.warpAffine(
                img, M, cam.image_size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            ),
            np.float32,
        )

    def stats(self) -> dict[str, Any]:
        return {
            "fps": self.fps,
            "frames": self.frames,
            "delay_s": self.delay,
            "capture_stamps": self.stamps,
        }

    def close(self) -> None:
        pass

    def __enter__(self) -> SimCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Truth:
    """What the laser tracker would say: the true target pose, recorded once."""

    target_pose: F64


class SimCell:
    """The whole simulated cell built from a cell config."""

    def __init__(self, config: SimSetup, clock: Clock) -> None:
        self.config = config
        self.clock = clock
        s = config.sim
        rng = np.random.default_rng(s.seed)
        self.rng = rng
        self.nominal = config.robot
        self.true_robot = perturbed_robot(
            self.nominal, rng, s.anchor_sigma_mm / 1000.0, s.pulley_radius_sigma_mm / 1000.0
        )
        target = np.r_[s.target_position_m, np.radians(s.target_orientation_deg)]
        offsets = rng.normal(0.0, s.length_offset_sigma_mm / 1000.0, self.nominal.n_cables)
        self.plant: TruePlant | PhysicalPlant
        if s.plant == "rigid":
            self.plant = TruePlant(self.true_robot, offsets, s.stretch_strain, target)
            vib = (s.vibration_mm / 1000.0, s.vibration_hz, s.vibration_decay_s)
        else:  # the modes of the stiffness replace the scripted vibration
            self.plant = PhysicalPlant(self.true_robot, offsets, target, s, clock)
            vib = (0.0, s.vibration_hz, s.vibration_decay_s)
        self.history = PoseHistory(clock.now(), target, vibration=vib)
        self.controller = SimController(self.nominal, self.plant, clock, self.history, target)
        # Ground truth of the mounting: the cell's geometry. The R_og the procedure is given may
        # be off by [sim] rog_error_deg (a laser-tracker measurement that was not done well).
        self.T_OG = np.eye(4)
        self.T_OG[:3, :3] = matrix_from_euler(np.radians(config.r_og_deg))
        self.T_OG[:3, 3] = s.ground_part_position_m
        self.R_og_given = matrix_from_euler(np.radians(s.rog_error_deg)) @ self.T_OG[:3, :3]
        self.T_PPp = pose_matrix(
            np.r_[s.platform_part_position_m, np.radians(s.platform_part_orientation_deg)]
        )
        self.camera = SimCamera(self)
        self.truth = Truth(target_pose=target)

    @property
    def true_pose(self) -> F64:
        return self.plant.pose.copy()

    def T_cw_true(self, pose: ArrayLike) -> F64:
        """Pattern-to-camera transform the camera sees with the platform at ``pose``."""
        T_GPp = np.linalg.inv(self.T_OG) @ pose_matrix(pose) @ self.T_PPp
        if self.config.mounting == "camera_fixed":
            return np.asarray(T_GPp, dtype=np.float64)  # G = camera, P' = pattern
        return np.asarray(np.linalg.inv(T_GPp), dtype=np.float64)  # P' = camera, G = pattern

    def set_commanded(self, pose: ArrayLike) -> None:
        """Jog the controller to ``pose`` at once (set-up only, not a procedure move)."""
        x = pose6(pose)
        self.controller._commanded = x.copy()
        self.plant.command_lengths(self.nominal.ik(x))
        self.history.add(self.clock.now(), self.plant.pose)

    def place_true(self, target: ArrayLike, iterations: int = 20) -> F64:
        """Put the true platform at ``target`` (the paper's manual installation, done with the
        simulator's ground truth); returns the commanded pose that gets it there."""
        x_t = pose6(target)
        cmd = x_t.copy()
        R_t = matrix_from_euler(x_t[3:])
        for _ in range(iterations):
            x = self.plant.pose_for(self.nominal.ik(cmd))
            dp, _ = pose_difference(x, x_t)
            R_c = matrix_from_euler(cmd[3:])
            R_c = R_t @ matrix_from_euler(x[3:]).T @ R_c
            cmd = np.r_[cmd[:3] - dp, euler_from_matrix(R_c)]
            if np.abs(dp).max() < 1e-10 and abs(np.linalg.norm(pose_difference(x, x_t)[1])) < 1e-10:
                break
        self.set_commanded(cmd)
        self.truth = Truth(target_pose=self.true_pose)
        return cmd

    def drift(self, drift_m: ArrayLike, drift_rad: ArrayLike) -> None:
        """Make the home drift: cable offsets change so that the same commanded pose now puts
        the true platform at ``truth + drift`` (creep, temperature, a slipped drum)."""
        x = self.true_pose
        R = matrix_from_euler(np.asarray(drift_rad, dtype=np.float64)) @ matrix_from_euler(x[3:])
        moved = np.r_[x[:3] + np.asarray(drift_m, dtype=np.float64), euler_from_matrix(R)]
        dl = self.true_robot.ik(moved) - self.true_robot.ik(x)
        self.plant.offsets = self.plant.offsets + dl
        self.plant.command_lengths(self.plant.lengths)
        self.history.add(self.clock.now(), self.plant.pose)
