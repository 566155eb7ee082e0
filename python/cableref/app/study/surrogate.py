"""The surrogate pose sensor: the rendered sensor's error as a fitted model, for large studies.

:func:`fit_surrogate` renders frames of the simulated cell at random poses about its target (the
camera preset's noise, blur and JPEG), measures them with the cell's real pose sensor and fits,
per camera preset, the per-frame error of the measured pose against the truth (in the camera
frame: translation m, a small rotation rad with ``R_meas = exp([e]x) R_true``): its bias and its
standard deviations as log-linear functions of the distance and the viewing angle, the
correlation of the six components, the share of frames without a pose and of outliers (beyond 6
robust sigmas) with their size. Stored as JSON (:meth:`SurrogateModel.save`).

``--sensor surrogate`` then runs a case without rendering: :class:`SurrogateCamera` makes frames
(tiny images) at the simulated camera's rate and delay and remembers the true pose each shows;
:class:`SurrogateSensor` answers each with the true pose and an error drawn from the model (the
case's seed). What the model leaves out: the pose-dependent part of the rendered sensor's error
beyond the linear trend (``bias_scatter``, stored, not drawn) and the tracker's behaviour.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cableref.app.cell import CellConfig, load_cell
from cableref.app.demo import Sensing
from cableref.base.arrays import F64
from cableref.base.clock import VirtualClock, sleep_until
from cableref.base.errors import ConfigError
from cableref.base.files import atomic_write_text, read_input_text
from cableref.camera.base import Frame
from cableref.robot.rotation import euler_from_matrix, matrix_from_euler
from cableref.sim.cell import SimCell
from cableref.vision import Camera, Pattern, PoseSource, make_sensor
from cableref.vision.measurement import PoseMeasurement
from cableref.vision.scene import ReferenceRecorder

#: The built-in model (fitted with ``cableref study fit-sensor``, see the README).
BUILTIN = Path(__file__).resolve().parents[2] / "data" / "sensors" / "homing.json"
FORMAT = "cableref-surrogate-sensor/1"
_TINY = np.zeros((8, 8), np.uint8)


def _rotvec(R: F64) -> F64:
    return np.asarray(cv2.Rodrigues(np.asarray(R, np.float64))[0], np.float64).reshape(3)


def view_of(T_cw: F64) -> tuple[float, float]:
    """Distance (m) of the pattern from the camera and the viewing angle (deg) between the
    optical axis and the pattern's normal."""
    return float(np.linalg.norm(T_cw[:3, 3])), math.degrees(math.acos(min(1.0, abs(T_cw[2, 2]))))


@dataclass(frozen=True)
class CameraModel:
    """The fitted error of one camera preset's sensor (see the module)."""

    d0: float
    a0: float
    bias: list[list[float]]  # 6 x 3: [1, d - d0, angle - a0] -> mean error
    log_std: list[list[float]]  # 6 x 3: -> log of the standard deviation
    corr: list[list[float]]  # 6 x 6
    p_lost: float
    p_outlier: float
    outlier_scale: float
    rms_px: float
    n_corners: int
    frames: int
    poses: int
    bias_scatter: list[float]

    def moments(self, d: float, a: float) -> tuple[F64, F64]:
        x = np.array([1.0, d - self.d0, a - self.a0])
        mean = np.asarray(self.bias, np.float64) @ x
        std = np.exp(np.asarray(self.log_std, np.float64) @ x)
        return mean, std

    def draw(self, T_true: F64, rng: np.random.Generator) -> PoseMeasurement | None:
        """One measured pose of a frame showing ``T_true``, or None (the pattern not found)."""
        if rng.random() < self.p_lost:
            return None
        mean, std = self.moments(*view_of(T_true))
        L = np.linalg.cholesky(np.asarray(self.corr, np.float64) + 1e-12 * np.eye(6))
        e = mean + std * (L @ rng.standard_normal(6))
        if rng.random() < self.p_outlier:
            e = mean + (e - mean) * self.outlier_scale
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(e[3:].reshape(3, 1))[0] @ T_true[:3, :3]
        T[:3, 3] = T_true[:3, 3] + e[:3]
        cov = np.outer(std, std) * np.asarray(self.corr, np.float64)
        return PoseMeasurement(
            T_cw=T,
            rvec=_rotvec(T[:3, :3]),
            tvec=T[:3, 3].copy(),
            reprojection_rms_px=self.rms_px,
            n_corners=self.n_corners,
            covariance=cov,
            image_points=np.zeros((0, 2)),
            object_points=np.zeros((0, 3)),
        )


class SurrogateCamera:
    """Frames at the simulated camera's rate and delay, each remembering the true pattern pose
    it shows (no image is rendered)."""

    def __init__(self, cell: SimCell) -> None:
        self.cell = cell
        s = cell.config.sim
        self.fps, self.delay, self.stamps = s.fps, s.delay_s, s.capture_stamps
        self.shown: dict[int, F64] = {}
        self._seq = 0
        self._last_t = -math.inf

    def latest(self, timeout: float = 5.0) -> Frame:
        now = self.cell.clock.now()
        t_f = math.floor(max(now, self._last_t) * self.fps + 1e-9) / self.fps + 1.0 / self.fps
        sleep_until(self.cell.clock, t_f)
        self._last_t = t_f
        self._seq += 1
        pose = self.cell.history.at(t_f - self.delay)
        self.shown = {self._seq: self.cell.T_cw_true(pose)}  # the newest only: one consumer
        captured = t_f - self.delay if self.stamps else None
        return Frame.from_gray(_TINY, self._seq, t_f, None, captured=captured)

    def stats(self) -> dict[str, Any]:
        return {"fps": self.fps, "frames": self._seq, "delay_s": self.delay, "surrogate": True}

    def close(self) -> None:
        pass

    def __enter__(self) -> SurrogateCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SurrogateSensor:
    """A :class:`~cableref.vision.PoseSource` whose poses are the truth plus the model's error."""

    def __init__(
        self,
        source: SurrogateCamera,
        model: CameraModel,
        camera: Camera,
        pattern: Pattern,
        seed: int,
    ) -> None:
        self._source, self._model = source, model
        self._camera, self._pattern = camera, pattern
        self._rng = np.random.default_rng([seed, 0x5EB5])
        self._reason: str | None = None

    @property
    def camera(self) -> Camera:
        return self._camera

    @property
    def pattern(self) -> Pattern:
        return self._pattern

    @property
    def last_reason(self) -> str | None:
        return self._reason

    @property
    def tracking(self) -> bool:
        return False

    @property
    def needs_reference(self) -> bool:
        return False

    def measure(self, image: object) -> PoseMeasurement | None:
        seq = getattr(image, "seq", None)
        T = self._source.shown.get(seq) if isinstance(seq, int) else None
        if T is None:
            self._reason = "surrogate sensor: not a frame of its camera"
            return None
        m = self._model.draw(T, self._rng)
        self._reason = None if m is not None else "pattern not found (surrogate: a lost frame)"
        return m

    def reset_tracking(self) -> None:
        pass

    def region_hint(self) -> tuple[int, int, int, int] | None:
        return None

    def reference_recorder(self) -> ReferenceRecorder | None:
        return None

    def with_reference(self, reference: object) -> PoseSource:
        return self


@dataclass(frozen=True)
class SurrogateModel:
    """The fitted models of a cell's camera presets."""

    cell: str
    cameras: dict[str, CameraModel]

    def sensing(self, *, seed: int) -> Sensing:
        """What ``run_demo(..., sensing=)`` takes: the surrogate camera and sensor of a cell."""

        def make(cell: SimCell) -> tuple[SurrogateCamera, PoseSource]:
            preset = cell.config.sim.camera
            if preset not in self.cameras:
                raise ConfigError(
                    f"surrogate sensor: no model for camera {preset!r} "
                    f"(fitted: {', '.join(sorted(self.cameras))})"
                )
            cam = SurrogateCamera(cell)
            model = self.cameras[preset]
            return cam, SurrogateSensor(cam, model, cell.config.camera, cell.config.pattern, seed)

        return make

    def save(self, path: Path) -> None:
        d = {
            "format": FORMAT,
            "cell": self.cell,
            "cameras": {k: vars(v) for k, v in self.cameras.items()},
        }
        atomic_write_text(path, json.dumps(d, indent=1) + "\n")


def load_model(path: str | Path | None) -> SurrogateModel:
    """A stored model (None: the built-in one)."""
    p = Path(path) if path is not None else BUILTIN
    try:
        d = json.loads(read_input_text(p, "surrogate sensor"))
        if d.get("format") != FORMAT:
            raise ConfigError(f"{p}: not a surrogate sensor ({FORMAT})")
        cams = {k: CameraModel(**v) for k, v in d["cameras"].items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{p}: not a surrogate sensor: {exc}") from None
    return SurrogateModel(cell=str(d.get("cell", "")), cameras=cams)


def _errors(
    cell: SimCell, sensor: PoseSource, frames: int, quality: list[tuple[float, int]]
) -> tuple[list[F64 | None], F64]:
    """``frames`` frames at the cell's current pose: each frame's error (None: not found); the
    reprojection error and corner count of each found frame are appended to ``quality``."""
    clock = cell.clock
    clock.sleep(cell.config.sim.delay_s + 0.5)  # frames that show the new pose only
    sensor.reset_tracking()
    T_true = cell.T_cw_true(cell.true_pose)
    out: list[F64 | None] = []
    for _ in range(frames):
        m = sensor.measure(cell.camera.latest())
        if m is None:
            out.append(None)
            continue
        quality.append((m.reprojection_rms_px, m.n_corners))
        dt = m.T_cw[:3, 3] - T_true[:3, 3]
        out.append(np.r_[dt, _rotvec(m.T_cw[:3, :3] @ T_true[:3, :3].T)])
    return out, T_true


def _fit_camera(cfg: CellConfig, poses: int, frames: int, seed: int) -> CameraModel:
    cell = SimCell(cfg, VirtualClock())
    sensor = make_sensor(cfg.camera, cfg.pattern)
    rng = np.random.default_rng(seed)
    target = np.r_[cfg.sim.target_position_m, np.radians(cfg.sim.target_orientation_deg)]
    views, means, stds, resid = [], [], [], []
    lost = total = 0
    quality: list[tuple[float, int]] = []
    for _ in range(poses):
        dx = rng.uniform(-0.02, 0.02, 3)
        da = np.radians(rng.uniform(-2.0, 2.0, 3))
        R = matrix_from_euler(da) @ matrix_from_euler(target[3:])
        cell.place_true(np.r_[target[:3] + dx, euler_from_matrix(R)])
        errs, T_true = _errors(cell, sensor, frames, quality)
        total += len(errs)
        found = np.array([e for e in errs if e is not None])
        lost += len(errs) - len(found)
        if len(found) < 3:
            continue
        views.append(view_of(T_true))
        means.append(found.mean(axis=0))
        stds.append(np.maximum(found.std(axis=0, ddof=1), 1e-9))
        resid.append(found - found.mean(axis=0))
    if len(views) < 3:
        raise ConfigError(f"fit-sensor: the pattern was found at only {len(views)} poses")
    v = np.array(views)
    d0, a0 = float(v[:, 0].mean()), float(v[:, 1].mean())
    X = np.c_[np.ones(len(v)), v[:, 0] - d0, v[:, 1] - a0]
    if len(v) < 6:  # too few poses for trends: constants only
        X[:, 1:] = 0.0
    bias, *_ = np.linalg.lstsq(X, np.array(means), rcond=None)
    log_std, *_ = np.linalg.lstsq(X, np.log(np.array(stds)), rcond=None)
    r = np.concatenate(resid)
    scale = 1.4826 * np.median(np.abs(r), axis=0) + 1e-12
    far = np.any(np.abs(r) > 6 * scale, axis=1)
    inl = r[~far]
    corr = np.corrcoef(inl.T) if len(inl) > 6 else np.eye(6)
    ratio = np.abs(r[far]) / np.maximum(inl.std(axis=0), 1e-12) if far.any() else np.zeros((0, 6))
    return CameraModel(
        d0=d0,
        a0=a0,
        bias=bias.T.tolist(),
        log_std=log_std.T.tolist(),
        corr=np.nan_to_num(corr).tolist(),
        p_lost=lost / max(total, 1),
        p_outlier=float(far.mean()),
        outlier_scale=float(np.median(ratio.max(axis=1))) if len(ratio) else 1.0,
        rms_px=float(np.mean([q[0] for q in quality])),
        n_corners=int(np.median([q[1] for q in quality])),
        frames=total,
        poses=len(views),
        bias_scatter=(np.array(means) - X @ bias).std(axis=0).tolist(),
    )


def fit_surrogate(
    cell: str | Path,
    *,
    cameras: tuple[str, ...] = ("default", "paper"),
    poses: int = 30,
    frames: int = 20,
    seed: int = 0,
) -> SurrogateModel:
    """Fit the surrogate of ``cell``'s sensor for each camera preset (see the module)."""
    from cableref.app.study.cases import cell_path

    p = cell_path(str(cell))
    fitted = {}
    for i, preset in enumerate(cameras):
        cfg = load_cell(p, camera_preset=preset)
        fitted[preset] = _fit_camera(cfg, poses, frames, seed + i)
    return SurrogateModel(cell=str(cell), cameras=fitted)


__all__ = ["SurrogateCamera", "SurrogateModel", "SurrogateSensor", "fit_surrogate", "load_model"]
