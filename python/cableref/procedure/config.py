"""``[procedure]`` of a cell: thresholds, saturations, timing and safety of the referencing.

:class:`ProcedureConfig` validates itself: every field's default and bounds are written once,
here, beside each other, and a value out of them is a ``ConfigError`` naming the field
(``procedure.window_s: must be > 0, got -1``), whether the config comes from a cell file
(:meth:`ProcedureConfig.from_table`), from code or from a command-line override
(``dataclasses.replace``). The upper bounds are far beyond any real cell, near enough that no
accepted value makes a run hang, spin or exhaust memory (``settle_s = 1e308`` and
``window_s = 1e9`` did). The machinery: :mod:`cableref.base.checks`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from cableref.base.checks import bounded, checked, from_table
from cableref.base.domain import SETTLE_MODES, SettleMode, StrategyName
from cableref.base.errors import ConfigError
from cableref.procedure.correction import CorrectionParams, strategy_name

#: The thresholds' and saturations' defaults are the core's (written once, in the Rust core).
_CORRECTION = CorrectionParams()


@dataclass(frozen=True)
class ProcedureConfig:
    """``[procedure]``: thresholds, saturations, timing and safety of the referencing procedure."""

    threshold_angle_deg: float = bounded(_CORRECTION.threshold_angle_deg)
    threshold_position_mm: float = bounded(_CORRECTION.threshold_position_mm)
    saturation_angle_deg: float = bounded(_CORRECTION.saturation_angle_deg)
    saturation_position_mm: float = bounded(_CORRECTION.saturation_position_mm)
    settle_s: float = bounded(2.0, hi=600.0)
    window_s: float = bounded(2.5, hi=600.0)
    min_frames: int = bounded(5, 1, 10_000, lo_closed=True)
    max_reprojection_px: float = bounded(1.0)
    max_iterations: int = bounded(40, 1, 1000, lo_closed=True)
    timeout_s: float = bounded(900.0, hi=86_400.0)
    divergence_iterations: int = bounded(3, 1, 1000, lo_closed=True)
    stall_iterations: int = bounded(10, 1, 1000, lo_closed=True)
    min_move_s: float = bounded(0.2, hi=600.0)
    #: The correction strategy (``paper``, ``geodesic``, ``jacobian``): checked here, once.
    strategy: StrategyName = "paper"
    frame_timeout_s: float = bounded(5.0, hi=600.0)
    #: "fixed": wait settle_s after a move (the paper); "timestamps": skip the frames the camera
    #: captured before the move ended plus vibration_settle_s, and start measuring at once.
    #: "still": count only the frames arriving the camera's latency (``[camera] latency_ms``;
    #: ``settle_s`` when the cell has none) after the move ended, and start measuring once the
    #: pose measured from them has held still within the sensor's noise for ``still_frames``
    #: frames in a row; status ``not_still`` when it has not within ``still_timeout_s``.
    settle_mode: SettleMode = "fixed"
    vibration_settle_s: float = bounded(0.3, hi=600.0)
    still_frames: int = bounded(4, 2, 1000, lo_closed=True)
    still_timeout_s: float = bounded(10.0, hi=600.0)
    #: End a window once every standard error is below this fraction of its threshold (0: off).
    early_stop_fraction: float = bounded(0.0, 0.0, 1.0, lo_closed=True, hi_open=True)
    #: Strategy jacobian: a rough guess of the lever arm from P to P' in H_P (m), a tape-measure
    #: figure; the sensitivity it starts from is corrected after every move anyway.
    lever_guess_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The envelope: how far from the run's start pose the procedure may ever command the
    #: platform, in position (mm) and in orientation (deg, the geodesic angle); a correction past
    #: either is refused before sending and the run ends with status ``envelope``.
    max_total_correction_mm: float = bounded(50.0, hi=10_000.0)
    max_total_correction_deg: float = bounded(5.0, hi=180.0)
    #: A final approach from one side, as machine tools do against backlash (any strategy):
    #: every correction first overshoots its target by ``approach_mm`` against
    #: ``approach_direction`` (a direction in H_O, made unit length) and then comes back along
    #: it, so that every cable ends its move travelling the same way each time; more than the
    #: winches' friction band over the smallest cable component of the direction (0: off).
    approach_mm: float = bounded(0.0, 0.0, 100.0, lo_closed=True)
    approach_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, self.checked(f.name, getattr(self, f.name)))

    @classmethod
    def checked(cls, name: str, value: object, key: str | None = None) -> Any:
        """``value`` checked as field ``name`` (converted: an int as a float, a list as a tuple),
        or a ``ConfigError`` naming ``key`` (default ``procedure.NAME``; a command-line option
        that overrides the field names itself, ``--window-s``)."""
        key = key or f"procedure.{name}"
        if name == "strategy":
            return strategy_name(value, key)
        if name == "settle_mode":
            if not isinstance(value, str) or value not in SETTLE_MODES:
                raise ConfigError(f"{key}: must be one of {', '.join(SETTLE_MODES)}, got {value!r}")
            return value
        out = checked(cls, name, value, key)
        if name == "approach_direction":
            n = math.hypot(*out)
            if n < 1e-9:
                raise ConfigError(f"{key}: must not be the zero vector")
            out = (out[0] / n, out[1] / n, out[2] / n)
        return out

    @classmethod
    def from_table(cls, table: object) -> ProcedureConfig:
        """The ``[procedure]`` table of a cell file (None: every default); an unknown key or a
        bad value is a ``ConfigError`` naming it."""
        out: ProcedureConfig = from_table(cls, "procedure", table)
        return out

    @property
    def correction(self) -> CorrectionParams:
        return CorrectionParams(
            threshold_angle_deg=self.threshold_angle_deg,
            threshold_position_mm=self.threshold_position_mm,
            saturation_angle_deg=self.saturation_angle_deg,
            saturation_position_mm=self.saturation_position_mm,
        )


__all__ = ["ProcedureConfig"]
