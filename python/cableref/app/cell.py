"""Cell configuration (TOML): robot, camera, pattern, mounting, R_og, procedure, controller, sim.

Every key is validated when the file is loaded; errors are ``ConfigError`` naming the file and the
key (``procedure.window_s: must be > 0``). Paths are relative to the cell file. Units are SI unless
the key's name says otherwise (``threshold_angle_deg``, ``drift_mm``).
"""

from __future__ import annotations

import contextlib
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cableref.base.arrays import F64
from cableref.base.checks import from_table
from cableref.base.domain import CONTROLLER_KINDS, MOUNTINGS, ControllerKind, Mounting
from cableref.base.errors import CablerefError, ConfigError
from cableref.base.files import atomic_write_text, loads_toml, read_input_text
from cableref.plc.ads.settings import AdsSettings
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
    ads: AdsSettings
    data_dir: Path
    sim: SimConfig = field(default_factory=SimConfig)
    #: ``[camera] latency_ms``: how long the camera's image lags behind the platform, as
    #: ``cableref camera latency`` measured it (None: not measured).
    camera_latency_ms: float | None = None

    @property
    def R_og(self) -> F64:
        return matrix_from_euler([math.radians(v) for v in self.r_og_deg])

    @property
    def camera_latency_s(self) -> float | None:
        """``[camera] latency_ms`` in seconds; None when the cell has none (settle_mode "still"
        then assumes ``procedure.settle_s``)."""
        return None if self.camera_latency_ms is None else self.camera_latency_ms / 1000.0

    def with_overrides(self, **kw: Any) -> CellConfig:
        return replace(self, **kw)

    def with_procedure(
        self,
        *,
        strategy: str | None = None,
        quick_measure: bool = False,
        settle: str | None = None,
    ) -> CellConfig:
        """The command line's procedure options over the file's: ``strategy`` (None keeps the
        file's); ``quick_measure``: stale frames skipped by their capture stamps instead of the
        fixed settle (unless ``settle`` says otherwise), and windows ended once the standard
        error is a quarter of the thresholds; ``settle``: the settle mode (``--settle``), None
        keeps the file's (or quick_measure's)."""
        check = ProcedureConfig.checked  # the option named in an error, not the field
        proc = self.procedure
        if strategy is not None:
            proc = replace(proc, strategy=check("strategy", strategy, "--strategy"))
        mode = None if settle is None else check("settle_mode", settle, "--settle")
        if quick_measure:
            proc = replace(proc, settle_mode="timestamps", early_stop_fraction=0.25)
        if mode is not None:
            proc = replace(proc, settle_mode=mode)
        return replace(self, procedure=proc)


def default_cell(name: str) -> Path:
    """The cell file shipped with the package (``homing`` or ``facade``)."""
    p = PACKAGE_DATA / "cells" / f"{name}.toml"
    if not p.exists():
        raise ConfigError(f"no built-in cell named {name!r} (have: homing, facade)")
    return p


#: The largest camera image side accepted (px): beyond any sensor, a bound on frame buffers.
MAX_IMAGE_SIDE = 20_000
#: The largest ``[camera] latency_ms`` accepted: a minute, far beyond any camera.
MAX_LATENCY_MS = 60_000.0


def _image_size(v: Any) -> tuple[int, int]:
    if (
        not isinstance(v, list)
        or len(v) != 2
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)
    ):
        raise ConfigError(f"camera.image_size: must be [width, height] in pixels, got {v!r}")
    w, h = v
    if not (1 <= w <= MAX_IMAGE_SIDE and 1 <= h <= MAX_IMAGE_SIDE):
        raise ConfigError(f"camera.image_size: each side in 1..{MAX_IMAGE_SIDE} px, got {v!r}")
    return (w, h)


def check_data_dir(d: Path) -> None:
    """``data_dir`` must be a directory that can be created and written, checked when the cell
    loads: a target measured for a whole window and then not storable is lost work. Nothing is
    created here (loading a cell has no side effects); the first existing ancestor must be a
    writable directory."""
    p = d
    while not p.exists():
        if p.is_symlink():  # a dangling link: mkdir would fail
            raise ConfigError(f"data_dir: {p} is a broken symbolic link")
        p = p.parent
    if not p.is_dir():
        what = "is a file" if p == d else f"cannot be created: {p} is a file"
        raise ConfigError(f"data_dir: {d} {what}, not a directory")
    if not os.access(p, os.W_OK | os.X_OK):
        what = "is not writable" if p == d else f"cannot be created: {p} is not writable"
        raise ConfigError(f"data_dir: {d} {what}")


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


def _camera_preset(
    camera: Camera, source: str, simd: dict[str, Any], override: str | None
) -> tuple[Camera, dict[str, Any]]:
    """Apply ``[sim] camera`` (or ``override``): the preset's intrinsics and ``[sim]`` values;
    the table's own tuning keys (``jitter_*``, ``vibration_*``) win."""
    name = override if override is not None else simd.get("camera", "default")
    if name not in CAMERA_PRESETS:
        raise ConfigError(f"sim.camera: must be one of {', '.join(CAMERA_PRESETS)}, got {name!r}")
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
    raw = loads_toml(read_input_text(p, "cell file"), str(p))
    try:
        return _parse(p, raw, camera_preset)
    except CablerefError as exc:
        # Named after the cell file, then the key (or the robot or camera file it names).
        raise ConfigError(f"{p}: {exc}") from None


def _camera_table(base: Path, cam: object) -> tuple[Camera, str, float | None]:
    """``[camera]``: the camera model (inline or from ``intrinsics``), its source and latency."""
    if not isinstance(cam, dict):
        raise ConfigError("camera: missing table [camera]")
    _reject_unknown(
        "camera",
        cam,
        {"intrinsics", "image_size", "camera_matrix", "dist_coeffs", "source", "latency_ms"},
    )
    latency_ms = None
    if "latency_ms" in cam:
        latency_ms = _number("camera.latency_ms", cam["latency_ms"], nonneg=True)
        if latency_ms > MAX_LATENCY_MS:
            raise ConfigError(
                f"camera.latency_ms: must be in [0, {MAX_LATENCY_MS:g}], got {latency_ms:g}"
            )
    if "intrinsics" in cam:
        camera = Camera.from_file(base / str(cam["intrinsics"]))
    else:
        for k in ("image_size", "camera_matrix"):
            if k not in cam:
                raise ConfigError(f"camera.{k}: missing (or give camera.intrinsics = FILE)")
        try:
            camera = Camera(
                camera_matrix=cam["camera_matrix"],
                dist_coeffs=cam.get("dist_coeffs", [0.0] * 5),
                image_size=_image_size(cam["image_size"]),
            )
        except (TypeError, ValueError) as exc:
            if isinstance(exc, CablerefError):
                raise ConfigError(f"camera: {exc}") from None
            raise ConfigError(f"camera.camera_matrix: not a 3 x 3 matrix ({exc})") from None
    source = cam.get("source", "sim")
    if not isinstance(source, str):
        raise ConfigError("camera.source: must be a string ('sim', an MJPEG URL, a folder)")
    return camera, source, latency_ms


def _mounting_table(mnt: object) -> tuple[Mounting, tuple[float, float, float]]:
    """``[mounting]``: which sensor part is on the platform, and R_og (deg)."""
    if not isinstance(mnt, dict):
        raise ConfigError("mounting: missing table [mounting] (kind, R_og_deg)")
    _reject_unknown("mounting", mnt, {"kind", "R_og_deg"})
    kind = mnt.get("kind")
    if kind not in MOUNTINGS:
        raise ConfigError(f"mounting.kind: must be one of {', '.join(MOUNTINGS)}, got {kind!r}")
    if "R_og_deg" not in mnt:
        raise ConfigError("mounting.R_og_deg: missing (orientation of G in O, Euler a, b, c deg)")
    r_og = _triple("mounting.R_og_deg", mnt["R_og_deg"])
    return kind, r_og


def _data_dir(data_dir: object) -> Path:
    """``data_dir``: where targets and runs go (relative to where the command runs), checked."""
    if not isinstance(data_dir, str) or not data_dir or "\x00" in data_dir:
        raise ConfigError("data_dir: must be a string (a directory)")
    ddir = Path(data_dir)
    if not ddir.is_absolute():
        ddir = Path.cwd() / ddir  # relative to where the command runs: the user's working data
    check_data_dir(ddir)
    return ddir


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

    camera, source, latency_ms = _camera_table(base, raw.get("camera"))

    pat = raw.get("pattern")
    if not isinstance(pat, dict) or "spec" not in pat:
        raise ConfigError("pattern.spec: missing (e.g. 'chessboard:9x6:26.1')")
    _reject_unknown("pattern", pat, {"spec"})
    pattern = Pattern.parse(str(pat["spec"]))

    kind, r_og = _mounting_table(raw.get("mounting"))

    proc = ProcedureConfig.from_table(raw.get("procedure"))
    lim = from_table(MotionLimits, "limits", raw.get("limits"))
    from_table(SimConfig, "sim", raw.get("sim"))  # the file's own values, before a preset's
    simd = dict(raw.get("sim") or {})
    camera, simd = _camera_preset(camera, source, simd, camera_preset)
    sim = SimConfig(**simd)

    controller = raw.get("controller", "sim")
    if controller not in CONTROLLER_KINDS:
        raise ConfigError(
            f"controller: must be one of {', '.join(CONTROLLER_KINDS)}, got {controller!r}"
        )
    ads = AdsSettings.from_table(raw.get("ads", {}))  # [ads] checked now, not on connect
    ddir = _data_dir(raw.get("data_dir", "cableref-data"))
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
        camera_latency_ms=latency_ms,
    )


#: A table header (``[name]``, ``[[name]]``), not a line of a multi-line array (``[1.0, 0.0],``).
_TABLE_HEADER = re.compile(r"^\s*\[\[?\s*[A-Za-z_\"'][^,=]*\]\]?\s*(#.*)?$")
_CAMERA_HEADER = re.compile(r"^\s*\[\s*camera\s*\]\s*(#.*)?$")
_LATENCY_LINE = re.compile(r"^\s*latency_ms\s*=")


def write_camera_latency(path: str | Path, latency_ms: float, comment: str = "") -> str:
    """Set ``[camera] latency_ms`` in the cell file at ``path``, atomically, changing nothing else:
    its line is replaced when there is one, else added after the last key of ``[camera]``; the
    comments, the order and the other keys stay as they were (checked by parsing the new text:
    the same tables and values apart from this one key). A symbolic link is followed, and the
    file keeps its permissions. Returns the line written (``latency_ms = 1524.9  # comment``)."""
    if not (math.isfinite(latency_ms) and 0.0 <= latency_ms <= MAX_LATENCY_MS):
        raise ConfigError(
            f"camera.latency_ms: must be in [0, {MAX_LATENCY_MS:g}], got {latency_ms}"
        )
    p = Path(path).resolve()
    text = read_input_text(p, "cell file")
    old = loads_toml(text, str(p))
    nl = "\r\n" if "\r\n" in text else "\n"
    lines = text.splitlines(keepends=True)
    header = next((i for i, ln in enumerate(lines) if _CAMERA_HEADER.match(ln)), None)
    if header is None:
        raise ConfigError(
            f"{p}: camera.latency_ms: the file has no [camera] table header to write it under "
            f"(an inline table or dotted keys); add `latency_ms = {latency_ms:.1f}` by hand"
        )
    end = next(
        (i for i in range(header + 1, len(lines)) if _TABLE_HEADER.match(lines[i])), len(lines)
    )
    line = f"latency_ms = {latency_ms:.1f}" + (f"  # {comment}" if comment else "")
    existing = [i for i in range(header + 1, end) if _LATENCY_LINE.match(lines[i])]
    if existing:
        lines[existing[0]] = line + nl
    else:
        last = max(
            (
                i
                for i in range(header, end)
                if lines[i].strip() and not lines[i].lstrip().startswith("#")
            ),
            default=header,
        )
        if not lines[last].endswith(("\n", "\r")):
            lines[last] += nl
        lines.insert(last + 1, line + nl)
    new_text = "".join(lines)
    new = loads_toml(new_text, f"{p} (as it would be written)")
    cam_old = {k: v for k, v in old.get("camera", {}).items() if k != "latency_ms"}
    cam_new = dict(new.get("camera", {}))
    written = cam_new.pop("latency_ms", None)
    rest_old = {k: v for k, v in old.items() if k != "camera"}
    rest_new = {k: v for k, v in new.items() if k != "camera"}
    if written != round(latency_ms, 1) or cam_old != cam_new or rest_old != rest_new:
        raise ConfigError(
            f"{p}: camera.latency_ms: could not be written without changing the rest of the "
            f"file; add `latency_ms = {latency_ms:.1f}` under [camera] by hand"
        )
    mode = p.stat().st_mode & 0o7777
    atomic_write_text(p, new_text)
    with contextlib.suppress(OSError):
        os.chmod(p, mode)
    return line
