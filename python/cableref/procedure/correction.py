"""The paper's correction law (eqs. 10 to 15), computed in the Rust core.

Orientation first (eq. 15): while any Euler angle of ``E^T`` is above its threshold, one
elementary rotation about the axis of largest error, saturated, premultiplies the commanded
orientation (eq. 12); then the position, saturated per component, is corrected by ``-dc_O``
(eq. 14). Only ``R_og`` enters, through ``dc_O`` and ``E``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cableref import _core
from cableref._arrays import F64, pose6
from cableref.rotation import PoseError


@dataclass(frozen=True)
class CorrectionParams:
    """Thresholds and saturations, in the units a person types."""

    threshold_angle_deg: float = 0.01
    threshold_position_mm: float = 0.1
    saturation_angle_deg: float = 3.0
    saturation_position_mm: float = 5.0

    def si(self) -> tuple[float, float, float, float]:
        return (
            math.radians(self.threshold_angle_deg),
            self.threshold_position_mm / 1000.0,
            math.radians(self.saturation_angle_deg),
            self.saturation_position_mm / 1000.0,
        )


@dataclass(frozen=True)
class Step:
    """One decision: ``converged``, ``rotate`` (axis 0/1/2 of H_O, angle rad) or ``translate``."""

    kind: str
    axis: int = 0
    angle_rad: float = 0.0
    delta_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def describe(self) -> str:
        if self.kind == "rotate":
            return f"rotate {math.degrees(self.angle_rad):+.4f} deg about {'xyz'[self.axis]}_O"
        if self.kind == "translate":
            d = ", ".join(f"{v * 1000:+.3f}" for v in self.delta_m)
            return f"translate [{d}] mm"
        return "converged"

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "axis": self.axis,
            "angle_deg": math.degrees(self.angle_rad),
            "delta_mm": [v * 1000 for v in self.delta_m],
        }


def paper_step(err: PoseError, params: CorrectionParams) -> Step:
    """The paper's decision for one measured error."""
    kind, axis, angle, delta = _core.paper_step(
        [float(v) for v in err.euler_et], [float(v) for v in err.dc_o], *params.si()
    )
    return Step(kind=kind, axis=axis, angle_rad=angle, delta_m=(delta[0], delta[1], delta[2]))


def apply_step(commanded: Any, step: Step) -> F64:
    """The next commanded pose: eq. 12 (rotation accumulated on the commanded orientation) or
    eq. 14 (translation accumulated on the commanded position)."""
    return _core.apply_step(
        pose6(commanded, "commanded"), step.kind, step.axis, step.angle_rad, list(step.delta_m)
    )


def error_metric(err: PoseError, params: CorrectionParams) -> tuple[float, float]:
    """Largest orientation and position errors in units of their thresholds."""
    a = float(np.max(np.abs(np.degrees(err.euler_et)))) / params.threshold_angle_deg
    p = float(np.max(np.abs(err.dc_o))) * 1000.0 / params.threshold_position_mm
    return a, p
