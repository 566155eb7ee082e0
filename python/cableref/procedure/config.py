"""``[procedure]`` of a cell: thresholds, saturations, timing and safety of the referencing.

:class:`ProcedureConfig` validates itself: every field's default and bounds are written once,
here, beside each other, and a value out of them is a ``ConfigError`` naming the field
(``procedure.window_s: must be > 0, got -1``), whether the config comes from a cell file
(:meth:`ProcedureConfig.from_table`), from code or from a command-line override
(``dataclasses.replace``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from cableref.base.domain import SETTLE_MODES, SettleMode, StrategyName
from cableref.base.errors import ConfigError
from cableref.procedure.correction import CorrectionParams, strategy_name

#: The thresholds' and saturations' defaults are the core's (written once, in the Rust core).
_CORRECTION = CorrectionParams()

#: How far each bound of a field goes, in its metadata: ``lo`` (exclusive unless
#: ``lo_closed``) and ``hi`` (inclusive unless ``hi_open``). The upper bounds are far beyond any
#: real cell, near enough that no accepted value makes a run hang, spin or exhaust memory
#: (``settle_s = 1e308`` and ``window_s = 1e9`` did).
_RANGE = "range"


def _range(
    lo: float = 0.0, hi: float = math.inf, *, lo_closed: bool = False, hi_open: bool = False
) -> dict[str, Any]:
    return {_RANGE: (lo, hi, lo_closed, hi_open)}


@dataclass(frozen=True)
class ProcedureConfig:
    """``[procedure]``: thresholds, saturations, timing and safety of the referencing procedure."""

    threshold_angle_deg: float = field(default=_CORRECTION.threshold_angle_deg, metadata=_range())
    threshold_position_mm: float = field(
        default=_CORRECTION.threshold_position_mm, metadata=_range()
    )
    saturation_angle_deg: float = field(default=_CORRECTION.saturation_angle_deg, metadata=_range())
    saturation_position_mm: float = field(
        default=_CORRECTION.saturation_position_mm, metadata=_range()
    )
    settle_s: float = field(default=2.0, metadata=_range(hi=600.0))
    window_s: float = field(default=2.5, metadata=_range(hi=600.0))
    min_frames: int = field(default=5, metadata=_range(1, 10_000, lo_closed=True))
    max_reprojection_px: float = field(default=1.0, metadata=_range())
    max_iterations: int = field(default=40, metadata=_range(1, 1000, lo_closed=True))
    timeout_s: float = field(default=900.0, metadata=_range(hi=86_400.0))
    divergence_iterations: int = field(default=3, metadata=_range(1, 1000, lo_closed=True))
    stall_iterations: int = field(default=10, metadata=_range(1, 1000, lo_closed=True))
    min_move_s: float = field(default=0.2, metadata=_range(hi=600.0))
    #: The correction strategy (``paper``, ``geodesic``, ``jacobian``): checked here, once.
    strategy: StrategyName = "paper"
    frame_timeout_s: float = field(default=5.0, metadata=_range(hi=600.0))
    #: "fixed": wait settle_s after a move (the paper); "timestamps": skip the frames the camera
    #: captured before the move ended plus vibration_settle_s, and start measuring at once.
    #: "still": count only the frames arriving the camera's latency (``[camera] latency_ms``;
    #: ``settle_s`` when the cell has none) after the move ended, and start measuring once the
    #: pose measured from them has held still within the sensor's noise for ``still_frames``
    #: frames in a row; status ``not_still`` when it has not within ``still_timeout_s``.
    settle_mode: SettleMode = "fixed"
    vibration_settle_s: float = field(default=0.3, metadata=_range(hi=600.0))
    still_frames: int = field(default=4, metadata=_range(2, 1000, lo_closed=True))
    still_timeout_s: float = field(default=10.0, metadata=_range(hi=600.0))
    #: End a window once every standard error is below this fraction of its threshold (0: off).
    early_stop_fraction: float = field(
        default=0.0, metadata=_range(0.0, 1.0, lo_closed=True, hi_open=True)
    )
    #: Strategy jacobian: a rough guess of the lever arm from P to P' in H_P (m), a tape-measure
    #: figure; the sensitivity it starts from is corrected after every move anyway.
    lever_guess_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The envelope: how far from the run's start pose the procedure may ever command the
    #: platform, in position (mm) and in orientation (deg, the geodesic angle); a correction past
    #: either is refused before sending and the run ends with status ``envelope``.
    max_total_correction_mm: float = field(default=50.0, metadata=_range(hi=10_000.0))
    max_total_correction_deg: float = field(default=5.0, metadata=_range(hi=180.0))

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, self.checked(f.name, getattr(self, f.name)))

    @classmethod
    def checked(cls, name: str, value: object, key: str | None = None) -> Any:
        """``value`` checked as field ``name`` (converted: an int as a float, a list as a tuple),
        or a ``ConfigError`` naming ``key`` (default ``procedure.NAME``; a command-line option
        that overrides the field names itself, ``--window-s``)."""
        f = {f.name: f for f in fields(cls)}[name]
        return _checked(key or f"procedure.{name}", name, value, f.default, f.metadata.get(_RANGE))

    @classmethod
    def from_table(cls, table: object) -> ProcedureConfig:
        """The ``[procedure]`` table of a cell file (None: every default); an unknown key or a
        bad value is a ``ConfigError`` naming it."""
        if table is None:
            return cls()
        if not isinstance(table, Mapping):
            raise ConfigError("procedure: must be a table")
        known = {f.name for f in fields(cls)}
        for k in table:
            if k not in known:
                raise ConfigError(
                    f"procedure.{k}: unknown key (allowed: {', '.join(sorted(known))})"
                )
        return cls(**table)

    @property
    def correction(self) -> CorrectionParams:
        return CorrectionParams(
            threshold_angle_deg=self.threshold_angle_deg,
            threshold_position_mm=self.threshold_position_mm,
            saturation_angle_deg=self.saturation_angle_deg,
            saturation_position_mm=self.saturation_position_mm,
        )


def _checked(
    key: str, name: str, v: Any, default: Any, bounds: tuple[float, float, bool, bool] | None
) -> Any:
    """``v`` for field ``name`` (the type of its default, within its bounds), or a ConfigError
    naming ``key``."""
    if name == "strategy":
        return strategy_name(v, key)
    if name == "settle_mode":
        if not isinstance(v, str) or v not in SETTLE_MODES:
            raise ConfigError(f"{key}: must be one of {', '.join(SETTLE_MODES)}, got {v!r}")
        return v
    if isinstance(default, tuple):
        if isinstance(v, str | bytes) or not hasattr(v, "__len__") or len(v) != 3:
            raise ConfigError(f"{key}: must be a list of 3 numbers, got {v!r}")
        return tuple(_number(f"{key}[{i}]", x) for i, x in enumerate(v))
    if isinstance(default, int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{key}: must be an integer, got {v!r}")
    else:
        v = _number(key, v)
    assert bounds is not None, name
    lo, hi, lo_closed, hi_open = bounds
    if (v < lo) if lo_closed else (v <= lo):
        raise ConfigError(f"{key}: must be {'>=' if lo_closed else '>'} {lo:g}, got {v:g}")
    if (v >= hi) if hi_open else (v > hi):
        interval = f"{'[' if lo_closed else '('}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ConfigError(f"{key}: must be in {interval}, got {v:g}")
    return v


def _number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{key}: must be a finite number, got {v!r}")
    return float(v)


__all__ = ["ProcedureConfig"]
