"""Cell configuration (TOML): robot, camera, pattern, mounting, R_og, procedure, controller, sim.

Every key is validated when the file is loaded; errors are ``ConfigError`` naming the file and the
key (``procedure.window_s: must be > 0``). Paths are relative to the cell file. Units are SI unless
the key's name says otherwise (``threshold_angle_deg``, ``drift_mm``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from cableref.base.arrays import F64
from cableref.base.domain import (
    CONTROLLER_KINDS,
    MOUNTINGS,
    SETTLE_MODES,
    STRATEGIES,
    ControllerKind,
    Mounting,
)
from cableref.base.errors import CablerefError, ConfigError
from cableref.procedure.config import ProcedureConfig
from cableref.robot import Robot
from cableref.robot.rotation import matrix_from_euler
from cableref.robot.trajectory import MotionLimits
from cableref.sim.camera_presets import CAMERA_PRESETS, TUNING_KEYS, preset_camera, preset_sim
from cableref.sim.config import SimConfig
from cableref.vision import Camera, Pattern

PACKAGE_DATA = Path(__file__).resolve().parents[1] / "data"


@dataclass(frozen=True)
class CellConfig:
    """A whole cell, loaded from a cell TOML file."""

    path: Path
    name: str
    robot_file: Path
    robot: Robot
    camera: Camera
    camera_source: str
    pattern: Pattern
    mounting: Mounting
    r_og_deg: tuple[float, float, float]
    procedure: ProcedureConfig
    limits: MotionLimits
    controller: ControllerKind
    ads: dict[str, Any]
    data_dir: Path
    sim: SimConfig = field(default_factory=SimConfig)

    @property
    def R_og(self) -> F64:
        return matrix_from_euler([math.radians(v) for v in self.r_og_deg])

    def with_overrides(self, **kw: Any) -> CellConfig:
        return replace(self, **kw)

    def with_procedure(
        self, *, strategy: str | None = None, quick_measure: bool = False
    ) -> CellConfig:
        """The command line's procedure options over the file's: ``strategy`` (None keeps the
        file's); ``quick_measure``: stale frames skipped by their capture stamps instead of the
        fixed settle, and windows ended once the standard error is a quarter of the thresholds."""
        proc = self.procedure
        if strategy is not None:
            if strategy not in STRATEGIES:
                raise ConfigError(
                    f"--strategy: unknown strategy {strategy!r} (have: {', '.join(STRATEGIES)})"
                )
            proc = replace(proc, strategy=strategy)
        if quick_measure:
            proc = replace(proc, settle_mode="timestamps", early_stop_fraction=0.25)
        return replace(self, procedure=proc)


def default_cell(name: str) -> Path:
    """The cell file shipped with the package (``homing`` or ``facade``)."""
    p = PACKAGE_DATA / "cells" / f"{name}.toml"
    if not p.exists():
        raise ConfigError(f"no built-in cell named {name!r} (have: homing, facade)")
    return p


def _reject_unknown(section: str, d: dict[str, Any], allowed: set[str]) -> None:
    for k in d:
        if k not in allowed:
            where = f"{section}.{k}" if section else k
            raise ConfigError(f"{where}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _number(key: str, v: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{key}: must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ConfigError(f"{key}: must be > 0, got {v}")
    if nonneg and v < 0:
        raise ConfigError(f"{key}: must be >= 0, got {v}")
    return float(v)


def _triple(key: str, v: Any) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise ConfigError(f"{key}: must be a list of 3 numbers, got {v!r}")
    a, b, c = (_number(f"{key}[{i}]", x) for i, x in enumerate(v))
    return (a, b, c)


def _section(
    cls: type, section: str, d: Any, *, positive: set[str] | None = None
) -> dict[str, Any]:
    """Validate table ``d`` against the dataclass fields of ``cls``; return its kwargs."""
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise ConfigError(f"{section}: must be a table")
    flds = {f.name: f for f in fields(cls)}
    _reject_unknown(section, d, set(flds))
    out: dict[str, Any] = {}
    positive = positive or set()
    for k, v in d.items():
        key = f"{section}.{k}"
        default = getattr(cls(), k)
        if isinstance(default, str):
            if not isinstance(v, str):
                raise ConfigError(f"{key}: must be a string")
            out[k] = v
        elif isinstance(default, bool):
            if not isinstance(v, bool):
                raise ConfigError(f"{key}: must be true or false")
            out[k] = v
        elif isinstance(default, int) and not isinstance(default, bool):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{key}: must be an integer, got {v!r}")
            if k in positive and v <= 0:
                raise ConfigError(f"{key}: must be > 0, got {v}")
            out[k] = v
        elif isinstance(default, tuple) or default is None:
            out[k] = _triple(key, v)
        else:
            out[k] = _number(key, v, positive=k in positive)
    return out


def _camera_preset(
    camera: Camera, source: str, simd: dict[str, Any], override: str | None
) -> tuple[Camera, dict[str, Any]]:
    """Apply ``[sim] camera`` (or ``override``): the preset's intrinsics and ``[sim]`` values;
    the table's own tuning keys (``jitter_*``, ``vibration_*``) win."""
    name = override if override is not None else simd.get("camera", "default")
    if name not in CAMERA_PRESETS:
        raise ConfigError(f"sim.camera: must be one of {', '.join(CAMERA_PRESETS)}, got {name!r}")
    for k in ("jitter_px", "jitter_roll_deg", "vibration_mm"):
        if k in simd and simd[k] < 0:
            raise ConfigError(f"sim.{k}: must be >= 0, got {simd[k]}")
    for k in ("vibration_hz", "vibration_decay_s"):
        if k in simd and simd[k] <= 0:
            raise ConfigError(f"sim.{k}: must be > 0, got {simd[k]}")
    cam = preset_camera(name)
    if cam is None:
        return camera, {**simd, "camera": name}
    if source != "sim":
        raise ConfigError(f"sim.camera: preset {name!r} needs camera.source = 'sim'")
    own = {k: simd[k] for k in TUNING_KEYS if k in simd}
    return cam, {**simd, **preset_sim(name), **own, "camera": name}


def load_cell(path: str | Path, *, camera_preset: str | None = None) -> CellConfig:
    """Load and validate a cell file; ``camera_preset`` overrides its ``[sim] camera``."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: cell file not found") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read cell file ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from exc
    try:
        return _parse(p, raw, camera_preset)
    except CablerefError as exc:
        if str(exc).startswith(str(p)):
            raise
        raise ConfigError(f"{p}: {exc}") from None


def _parse(p: Path, raw: dict[str, Any], camera_preset: str | None = None) -> CellConfig:
    base = p.resolve().parent
    _reject_unknown(
        "",
        raw,
        {
            "name",
            "robot",
            "controller",
            "data_dir",
            "camera",
            "pattern",
            "mounting",
            "procedure",
            "limits",
            "ads",
            "sim",
        },
    )
    if "robot" not in raw or not isinstance(raw["robot"], str):
        raise ConfigError("robot: missing (path of the robot file, relative to the cell file)")
    robot_file = (base / raw["robot"]).resolve()
    robot = Robot.from_toml(robot_file)

    cam = raw.get("camera")
    if not isinstance(cam, dict):
        raise ConfigError("camera: missing table [camera]")
    _reject_unknown(
        "camera", cam, {"intrinsics", "image_size", "camera_matrix", "dist_coeffs", "source"}
    )
    if "intrinsics" in cam:
        camera = Camera.from_file(base / str(cam["intrinsics"]))
    else:
        for k in ("image_size", "camera_matrix"):
            if k not in cam:
                raise ConfigError(f"camera.{k}: missing (or give camera.intrinsics = FILE)")
        camera = Camera(
            camera_matrix=cam["camera_matrix"],
            dist_coeffs=cam.get("dist_coeffs", [0.0] * 5),
            image_size=tuple(cam["image_size"]),
        )
    source = cam.get("source", "sim")
    if not isinstance(source, str):
        raise ConfigError("camera.source: must be a string ('sim', an MJPEG URL, a folder)")

    pat = raw.get("pattern")
    if not isinstance(pat, dict) or "spec" not in pat:
        raise ConfigError("pattern.spec: missing (e.g. 'chessboard:9x6:26.1')")
    _reject_unknown("pattern", pat, {"spec"})
    pattern = Pattern.parse(str(pat["spec"]))

    mnt = raw.get("mounting")
    if not isinstance(mnt, dict):
        raise ConfigError("mounting: missing table [mounting] (kind, R_og_deg)")
    _reject_unknown("mounting", mnt, {"kind", "R_og_deg"})
    kind = mnt.get("kind")
    if kind not in MOUNTINGS:
        raise ConfigError(f"mounting.kind: must be one of {', '.join(MOUNTINGS)}, got {kind!r}")
    if "R_og_deg" not in mnt:
        raise ConfigError("mounting.R_og_deg: missing (orientation of G in O, Euler a, b, c deg)")
    r_og = _triple("mounting.R_og_deg", mnt["R_og_deg"])

    proc = ProcedureConfig(
        **_section(
            ProcedureConfig,
            "procedure",
            raw.get("procedure"),
            positive={f.name for f in fields(ProcedureConfig)}
            - {"strategy", "settle_mode", "early_stop_fraction"},
        )
    )
    if proc.settle_mode not in SETTLE_MODES:
        raise ConfigError(
            f"procedure.settle_mode: must be one of {', '.join(SETTLE_MODES)}, "
            f"got {proc.settle_mode!r}"
        )
    if not 0.0 <= proc.early_stop_fraction < 1.0:
        raise ConfigError(
            f"procedure.early_stop_fraction: must be in [0, 1), got {proc.early_stop_fraction}"
        )
    if proc.strategy not in STRATEGIES:
        raise ConfigError(
            f"procedure.strategy: must be one of {', '.join(STRATEGIES)}, got {proc.strategy!r}"
        )
    lim = MotionLimits(
        **_section(
            MotionLimits,
            "limits",
            raw.get("limits"),
            positive={f.name for f in fields(MotionLimits)},
        )
    )
    simd = _section(SimConfig, "sim", raw.get("sim"))
    for k in (
        "noise_std",
        "blur_px",
        "delay_s",
        "anchor_sigma_mm",
        "pulley_radius_sigma_mm",
        "length_offset_sigma_mm",
        "stretch_strain",
    ):
        if k in simd and simd[k] < 0:
            raise ConfigError(f"sim.{k}: must be >= 0, got {simd[k]}")
    if "fps" in simd and simd["fps"] <= 0:
        raise ConfigError(f"sim.fps: must be > 0, got {simd['fps']}")
    if "jpeg_quality" in simd and not 1 <= simd["jpeg_quality"] <= 100:
        raise ConfigError(f"sim.jpeg_quality: must be in 1..100, got {simd['jpeg_quality']}")
    camera, simd = _camera_preset(camera, source, simd, camera_preset)
    sim = SimConfig(**simd)

    controller = raw.get("controller", "sim")
    if controller not in CONTROLLER_KINDS:
        raise ConfigError(
            f"controller: must be one of {', '.join(CONTROLLER_KINDS)}, got {controller!r}"
        )
    ads = raw.get("ads", {})
    if not isinstance(ads, dict):
        raise ConfigError("ads: must be a table")
    data_dir = raw.get("data_dir", "cableref-data")
    if not isinstance(data_dir, str):
        raise ConfigError("data_dir: must be a string (a directory)")
    ddir = Path(data_dir)
    if not ddir.is_absolute():
        ddir = Path.cwd() / ddir  # relative to where the command runs: the user's working data
    return CellConfig(
        path=p,
        name=str(raw.get("name", p.stem)),
        robot_file=robot_file,
        robot=robot,
        camera=camera,
        camera_source=source,
        pattern=pattern,
        mounting=kind,
        r_og_deg=r_og,
        procedure=proc,
        limits=lim,
        controller=controller,
        ads=ads,
        data_dir=ddir,
        sim=sim,
    )
