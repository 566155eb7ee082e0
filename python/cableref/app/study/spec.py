"""A study's spec (``cableref study SPEC.toml``): the base cell, the axes and how they are sampled,
the seeds per case; and the cases it makes, each with its own id and seed.

An axis name maps onto a cell key (``sim.noise_std``, ``procedure.window_s``: any dotted
``SECTION.KEY`` of the cell file) or onto a demo option (``strategy``, ``rog_error_deg``,
``camera`` ...); :data:`AXES` is the table of the known short names. A cell key's value is checked
by the cell file's own rules when the study starts (:mod:`cableref.app.study.cases`), so an axis
the cell does not know yet (``plant`` before ``[sim] plant`` exists) is refused by name there.

```toml
cell = "homing"            # a built-in cell's name or a path
seeds = 2                  # seeds per case
[axes]
strategy = ["paper", "jacobian"]
rog_error_deg = [[0, 0, 0], [30, 0, 0]]
```
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cableref.base.errors import ConfigError
from cableref.base.files import loads_toml, read_input_text
from cableref.reports.study import OUTCOME_COLUMNS

#: Where an axis goes: ("demo", DemoOptions field) or ("cell", "section.key").
Target = tuple[str, str]

#: The known axes by their short name. Any ``SECTION.KEY`` of the cell file is an axis too.
AXES: dict[str, Target] = {
    "strategy": ("demo", "strategy"),
    "rog_error_deg": ("demo", "rog_error_deg"),
    "drift_mm": ("demo", "drift_mm"),
    "drift_deg": ("demo", "drift_deg"),
    "camera": ("demo", "camera_preset"),
    "estimate_rog": ("demo", "estimate_rog"),
    "quick_measure": ("demo", "quick_measure"),
    "settle": ("demo", "settle"),
    "pattern": ("demo", "pattern"),
    "occlusion": ("demo", "occlusion_fraction"),
    "capture_stamps": ("demo", "capture_stamps"),
    "plant": ("cell", "sim.plant"),
    "noise_std": ("cell", "sim.noise_std"),
    "blur_px": ("cell", "sim.blur_px"),
    "jpeg_quality": ("cell", "sim.jpeg_quality"),
    "fps": ("cell", "sim.fps"),
    "delay_s": ("cell", "sim.delay_s"),
    "jitter_px": ("cell", "sim.jitter_px"),
    "vibration_mm": ("cell", "sim.vibration_mm"),
    "stretch_strain": ("cell", "sim.stretch_strain"),
    "anchor_sigma_mm": ("cell", "sim.anchor_sigma_mm"),
    "threshold_position_mm": ("cell", "procedure.threshold_position_mm"),
    "threshold_angle_deg": ("cell", "procedure.threshold_angle_deg"),
    "saturation_position_mm": ("cell", "procedure.saturation_position_mm"),
    "saturation_angle_deg": ("cell", "procedure.saturation_angle_deg"),
    "window_s": ("cell", "procedure.window_s"),
    "settle_s": ("cell", "procedure.settle_s"),
    "max_iterations": ("cell", "procedure.max_iterations"),
    "min_frames": ("cell", "procedure.min_frames"),
}
#: Cell sections an axis may name as ``SECTION.KEY``.
CELL_SECTIONS = ("sim", "procedure", "limits", "camera", "mounting", "pattern")
DESIGNS = ("grid", "lhs")
SENSORS = ("rendered", "surrogate")
#: At most this many cases in one study (10,800 is the issue's map; the cap keeps a typo sane).
MAX_CASES = 1_000_000

Value = bool | int | float | str | tuple[float, ...] | tuple[tuple[float, ...], ...]


def axis_target(name: str) -> Target:
    """Where the axis ``name`` goes, or a ConfigError naming it and the known axes."""
    if name in AXES:
        return AXES[name]
    section, dot, key = name.partition(".")
    if dot and section in CELL_SECTIONS and key:
        return ("cell", name)
    known = ", ".join(sorted(AXES))
    raise ConfigError(
        f"axes.{name}: not a known axis ({known}) nor a cell key SECTION.KEY "
        f"(SECTION one of {', '.join(CELL_SECTIONS)})"
    )


def _value(where: str, v: Any) -> Value:
    """One axis value: a bool, number, string, or a list of numbers (a tuple)."""
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int | float):
        if not math.isfinite(v):
            raise ConfigError(f"{where}: must be finite, got {v}")
        return v
    if isinstance(v, list) and v and all(isinstance(x, list) for x in v):  # a matrix
        rows = tuple(_value(f"{where}[{i}]", x) for i, x in enumerate(v))
        if not all(
            isinstance(r, tuple) and all(isinstance(x, int | float) for x in r) for r in rows
        ):
            raise ConfigError(f"{where}: a matrix is a list of lists of numbers, got {v!r}")
        return rows  # type: ignore[return-value]
    if (
        isinstance(v, list)
        and v
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    ):
        if not all(math.isfinite(x) for x in v):
            raise ConfigError(f"{where}: must be finite, got {v}")
        return tuple(v)  # ints stay ints: a cell key may want them ([camera] image_size)
    raise ConfigError(
        f"{where}: expected a bool, number, string, list of numbers or of lists, got {v!r}"
    )


def kind_of(v: Value) -> str:
    """The column type of a value: ``bool``, ``int``, ``float``, ``str``, ``list`` or ``matrix``."""
    if isinstance(v, tuple):
        return "matrix" if v and isinstance(v[0], tuple) else "list"
    return {bool: "bool", int: "int", float: "float", str: "str"}[type(v)]


def value_kind(name: str, values: list[Value]) -> str:
    """The column type of an axis (:func:`kind_of` its values, ints among floats floats)."""
    kinds = {kind_of(v) for v in values}
    if kinds == {"int", "float"}:
        return "float"
    if len(kinds) != 1:
        raise ConfigError(f"axes.{name}: values of one kind, got {', '.join(sorted(kinds))}")
    return kinds.pop()


@dataclass(frozen=True)
class Axis:
    """One axis: its values (a grid's), or a range ``[lo, hi]`` (numbers or lists of numbers)
    that a Latin hypercube samples."""

    name: str
    target: Target
    values: tuple[Value, ...] = ()
    lo: Value | None = None
    hi: Value | None = None

    @property
    def kind(self) -> str:
        if self.values:
            return value_kind(self.name, list(self.values))
        assert self.lo is not None and self.hi is not None
        return "list" if isinstance(self.lo, tuple) else "float"


def _axis(name: str, raw: Any) -> Axis:
    where = f"axes.{name}"
    target = axis_target(name)
    if isinstance(raw, dict):
        if set(raw) != {"range"} or not isinstance(raw["range"], list) or len(raw["range"]) != 2:
            raise ConfigError(f"{where}: a table must be {{ range = [LO, HI] }}, got {raw!r}")
        lo, hi = (_value(f"{where}.range", v) for v in raw["range"])
        ok = (isinstance(lo, int | float) and isinstance(hi, int | float) and lo < hi) or (
            isinstance(lo, tuple) and isinstance(hi, tuple) and len(lo) == len(hi)
        )
        if not ok or isinstance(lo, bool | str) or isinstance(hi, bool | str):
            raise ConfigError(f"{where}.range: two numbers LO < HI or two lists of one length")
        return Axis(name, target, lo=lo, hi=hi)
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{where}: a non-empty list of values or {{ range = [LO, HI] }}")
    values = tuple(_value(f"{where}[{i}]", v) for i, v in enumerate(raw))
    value_kind(name, list(values))
    if len(set(values)) != len(values):
        raise ConfigError(f"{where}: a value is listed twice")
    return Axis(name, target, values=values)


@dataclass(frozen=True)
class Case:
    """One case: the axis values (and the fixed ones), the replicate and its own seed."""

    index: int
    values: dict[str, Value]
    replicate: int
    seed: int
    case_id: str


@dataclass(frozen=True)
class StudySpec:
    """A study as its spec file says (:func:`load_spec`)."""

    cell: str
    seeds: int
    axes: tuple[Axis, ...]
    fixed: dict[str, Value]
    design: str = "grid"
    samples: int = 0
    seed: int = 0
    sensor: str = "rendered"
    surrogate: str | None = None
    timeout_s: float = 900.0
    scenario: str = "homing"
    #: the outcome columns kept (None: all); the identity, ``status`` and ``error`` always are
    outcomes: tuple[str, ...] | None = None
    #: the spec's own text's canonical JSON (what a restart compares)
    canonical: str = ""

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.canonical.encode()).hexdigest()[:16]

    def cases(self) -> list[Case]:
        """Every case, in a fixed order: the design's points, each ``seeds`` times."""
        points = self._grid() if self.design == "grid" else self._lhs()
        out: list[Case] = []
        for values in points:
            for r in range(self.seeds):
                key = json.dumps(
                    {"values": values, "replicate": r, "seed": self.seed}, sort_keys=True
                )
                h = hashlib.sha256(key.encode()).digest()
                # [sim] seed; below 2**31 less the offsets the simulated camera adds to it (a C int)
                seed = int.from_bytes(h[:4], "little") % 2_000_000_000
                out.append(Case(len(out), {**values, **self.fixed}, r, seed, h[4:12].hex()))
        return out

    def _grid(self) -> list[dict[str, Value]]:
        points: list[dict[str, Value]] = [{}]
        for ax in self.axes:
            points = [{**p, ax.name: v} for p in points for v in ax.values]
        return points

    def _lhs(self) -> list[dict[str, Value]]:
        """A Latin hypercube of ``samples`` points: each axis cut into ``samples`` strata, one
        point in each, the strata shuffled per axis (the study's ``seed``); a list of values is
        sampled by stratum too (each value about equally often)."""
        n = self.samples
        rng = np.random.default_rng(self.seed)
        cols: dict[str, list[Value]] = {}
        for ax in self.axes:
            u = (rng.permutation(n) + rng.random(n)) / n
            if ax.values:
                cols[ax.name] = [
                    ax.values[min(int(x * len(ax.values)), len(ax.values) - 1)] for x in u
                ]
            elif isinstance(ax.lo, tuple) and isinstance(ax.hi, tuple):
                lo, hi = np.array(ax.lo), np.array(ax.hi)
                cols[ax.name] = [tuple(float(c) for c in lo + x * (hi - lo)) for x in u]
            else:
                assert isinstance(ax.lo, int | float) and isinstance(ax.hi, int | float)
                cols[ax.name] = [float(ax.lo + x * (ax.hi - ax.lo)) for x in u]
        return [{k: c[i] for k, c in cols.items()} for i in range(n)]


def jsonable(v: Any) -> Any:
    return [jsonable(x) for x in v] if isinstance(v, tuple) else v


def _int(where: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ConfigError(f"{where}: an integer in [{lo}, {hi}], got {v!r}")
    return v


_KEYS = {
    "cell",
    "scenario",
    "seeds",
    "design",
    "samples",
    "seed",
    "sensor",
    "surrogate",
    "timeout_s",
    "axes",
    "fixed",
    "outcomes",
}


#: The outcome columns a spec may name in ``outcomes`` (the rows' own, written once).
OUTCOMES = OUTCOME_COLUMNS


def _outcomes(v: Any) -> tuple[str, ...] | None:
    if v is None:
        return None
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"outcomes: a list of column names, got {v!r}")
    bad = [x for x in v if x not in OUTCOMES]
    if bad:
        raise ConfigError(f"outcomes: {bad[0]} is not an outcome ({', '.join(OUTCOMES)})")
    return tuple(v)


def _heads(raw: dict[str, Any], base: Path) -> tuple[str, str, str, str, str | None]:
    """The spec's cell, scenario, design, sensor and surrogate model, checked."""
    cell = raw.get("cell", "homing")
    if not isinstance(cell, str) or not cell:
        raise ConfigError(f"cell: a built-in cell's name or a path, got {cell!r}")
    if cell.endswith(".toml"):
        cell = str((base / cell).resolve())
    scenario = raw.get("scenario", "facade" if Path(cell).stem.startswith("facade") else "homing")
    if scenario not in ("homing", "facade"):
        raise ConfigError(f"scenario: homing or facade, got {scenario!r}")
    design = raw.get("design", "grid")
    if design not in DESIGNS:
        raise ConfigError(f"design: one of {', '.join(DESIGNS)}, got {design!r}")
    sensor = raw.get("sensor", "rendered")
    if sensor not in SENSORS:
        raise ConfigError(f"sensor: one of {', '.join(SENSORS)}, got {sensor!r}")
    surrogate = raw.get("surrogate")
    if surrogate is not None:
        if not isinstance(surrogate, str):
            raise ConfigError(f"surrogate: a path to a fitted sensor, got {surrogate!r}")
        surrogate = str((base / surrogate).resolve())
    return cell, scenario, design, sensor, surrogate


def parse_spec(raw: dict[str, Any], base: Path) -> StudySpec:
    """A spec from its parsed TOML; ``base`` is where relative paths start (the spec's folder)."""
    unknown = sorted(set(raw) - _KEYS)
    if unknown:
        raise ConfigError(f"{unknown[0]}: not a study key ({', '.join(sorted(_KEYS))})")
    cell, scenario, design, sensor, surrogate = _heads(raw, base)
    axes_raw = raw.get("axes", {})
    fixed_raw = raw.get("fixed", {})
    if not isinstance(axes_raw, dict) or not isinstance(fixed_raw, dict):
        raise ConfigError("axes, fixed: tables of NAME = values")
    axes = tuple(_axis(k, v) for k, v in axes_raw.items())
    fixed: dict[str, Value] = {}
    for k, v in fixed_raw.items():
        axis_target(k)
        if k in axes_raw:
            raise ConfigError(f"fixed.{k}: also an axis")
        fixed[k] = _value(f"fixed.{k}", v)
    samples = 0
    if design == "lhs":
        samples = _int("samples", raw.get("samples"), 1, MAX_CASES)
    elif "samples" in raw:
        raise ConfigError('samples: only with design = "lhs"')
    elif any(ax.lo is not None for ax in axes):
        raise ConfigError('axes: a range needs design = "lhs" (a grid takes lists of values)')
    timeout = raw.get("timeout_s", 900.0)
    if (
        isinstance(timeout, bool)
        or not isinstance(timeout, int | float)
        or not 0 < timeout <= 86400
    ):
        raise ConfigError(f"timeout_s: seconds in (0, 86400], got {timeout!r}")
    canon = {
        **{k: v for k, v in raw.items() if k not in ("axes", "fixed")},
        "cell": cell,
        "axes": {
            a.name: [jsonable(v) for v in a.values] or [jsonable(a.lo), jsonable(a.hi)]
            for a in axes
        },
        "fixed": {k: jsonable(v) for k, v in fixed.items()},
    }
    spec = StudySpec(
        cell=cell,
        seeds=_int("seeds", raw.get("seeds", 1), 1, 100_000),
        axes=axes,
        fixed=fixed,
        design=design,
        samples=samples,
        seed=_int("seed", raw.get("seed", 0), 0, 2**32 - 1),
        sensor=sensor,
        surrogate=surrogate,
        timeout_s=float(timeout),
        outcomes=_outcomes(raw.get("outcomes")),
        scenario=scenario,
        canonical=json.dumps(canon, sort_keys=True),
    )
    n = (samples if design == "lhs" else math.prod(len(a.values) for a in axes)) * spec.seeds
    if n > MAX_CASES:
        raise ConfigError(f"axes: {n} cases, more than {MAX_CASES}")
    return spec


def load_spec(path: str | Path, *, sensor: str | None = None) -> StudySpec:
    """Load and check a study spec; ``sensor`` (the command line's ``--sensor``) over its own."""
    p = Path(path)
    raw = loads_toml(read_input_text(p, "study spec"), str(p))
    if sensor is not None:
        raw["sensor"] = sensor
    try:
        return parse_spec(raw, p.parent)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


__all__ = [
    "AXES",
    "Axis",
    "Case",
    "StudySpec",
    "axis_target",
    "jsonable",
    "kind_of",
    "load_spec",
    "parse_spec",
]
