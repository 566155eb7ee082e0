"""The paper's correction law (eqs. 10 to 15), computed in the Rust core.

Orientation first (eq. 15): while any Euler angle of ``E^T`` is above its threshold, one
elementary rotation about the axis of largest error, saturated, premultiplies the commanded
orientation (eq. 12); then the position, saturated per component, is corrected by ``-dc_O``
(eq. 14). Only ``R_og`` enters, through ``dc_O`` and ``E``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from cableref import _core
from cableref.base.arrays import F64, pose6
from cableref.base.domain import Mounting, StrategyName
from cableref.base.errors import ConfigError, InputError
from cableref.robot.rotation import PoseError, angle_between
from cableref.vision.filters import PoseEstimate

_DEFAULT = _core.CorrectionParams


@dataclass(frozen=True)
class CorrectionParams:
    """Thresholds and saturations, in the units a person types; the defaults are the core's
    (paper section 4.3), the strategies' tuning is the core's default."""

    threshold_angle_deg: float = _DEFAULT.THRESHOLD_ANGLE_DEG
    threshold_position_mm: float = _DEFAULT.THRESHOLD_POSITION_MM
    saturation_angle_deg: float = _DEFAULT.SATURATION_ANGLE_DEG
    saturation_position_mm: float = _DEFAULT.SATURATION_POSITION_MM

    def core(self) -> _core.CorrectionParams:
        """The core's parameters (rad, m); raises ``InputError`` for a value that is not a
        finite number > 0."""
        return _core.CorrectionParams(
            threshold_angle=math.radians(self.threshold_angle_deg),
            threshold_position=self.threshold_position_mm / 1000.0,
            saturation_angle=math.radians(self.saturation_angle_deg),
            saturation_position=self.saturation_position_mm / 1000.0,
        )


Vec3 = tuple[float, float, float]

_KINDS = {k.label: k for k in _core.StepKind.variants()}


@dataclass(frozen=True)
class Step:
    """One decision: ``converged``; ``rotate`` (axis 0/1/2 of H_O, angle rad); ``translate``
    (``delta_m``); ``twist`` (``delta_m`` and the rotation vector ``rotvec_rad``, in one move).

    The core's :class:`cableref._core.Step` with the kind as the name logs and reports use."""

    kind: str
    axis: int = 0
    angle_rad: float = 0.0
    delta_m: Vec3 = (0.0, 0.0, 0.0)
    rotvec_rad: Vec3 = (0.0, 0.0, 0.0)

    @classmethod
    def from_core(cls, s: _core.Step) -> Step:
        return cls(s.kind.label, s.axis, s.angle_rad, s.delta_m, s.rotvec_rad)

    def core(self) -> _core.Step:
        kind = _KINDS.get(self.kind)
        if kind is None:
            raise InputError(
                f"kind: must be converged, rotate, translate or twist, got {self.kind!r}"
            )
        return _core.Step(
            kind,
            axis=self.axis,
            angle_rad=self.angle_rad,
            delta_m=self.delta_m,
            rotvec_rad=self.rotvec_rad,
        )

    def describe(self) -> str:
        d = ", ".join(f"{v * 1000:+.3f}" for v in self.delta_m)
        if self.kind == "rotate":
            return f"rotate {math.degrees(self.angle_rad):+.4f} deg about {'xyz'[self.axis]}_O"
        if self.kind == "translate":
            return f"translate [{d}] mm"
        if self.kind == "twist":
            w = np.asarray(self.rotvec_rad)
            n = float(np.linalg.norm(w))
            axis = ", ".join(f"{v:+.3f}" for v in (w / n if n > 0 else w))
            return f"twist [{d}] mm, {math.degrees(n):.4f} deg about [{axis}]"
        return "converged"

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "axis": self.axis,
            "angle_deg": math.degrees(self.angle_rad),
            "delta_mm": [v * 1000 for v in self.delta_m],
            "rotvec_deg": [math.degrees(v) for v in self.rotvec_rad],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Step:
        """The inverse of :meth:`to_dict`, for a logged step (the reports describe it with
        :meth:`describe`); absent fields are zero. An InputError for an unknown kind or axis or a
        vector that is not 3 long, which ``describe`` would otherwise misname."""
        kind = str(d["kind"])
        axis = int(d.get("axis", 0))
        if kind not in ("converged", "rotate", "translate", "twist") or axis not in (0, 1, 2):
            raise InputError(f"step: kind {kind!r} with axis {axis} is no step of the procedure")
        dm = [float(v) / 1000.0 for v in d.get("delta_mm", (0.0, 0.0, 0.0))]
        w = [math.radians(float(v)) for v in d.get("rotvec_deg", (0.0, 0.0, 0.0))]
        if len(dm) != 3 or len(w) != 3:
            raise InputError(f"step: delta_mm and rotvec_deg must have 3 components, got {d!r}")
        angle = math.radians(float(d.get("angle_deg", 0.0)))
        return cls(kind, axis, angle, (dm[0], dm[1], dm[2]), (w[0], w[1], w[2]))


def paper_step(err: PoseError, params: CorrectionParams) -> Step:
    """The paper's decision for one measured error."""
    return Step.from_core(_core.paper_step(err, params.core()))


def geodesic_step(err: PoseError, params: CorrectionParams) -> Step:
    """Strategy geodesic: the whole orientation error in one rotation about its axis, then
    position as the paper."""
    return Step.from_core(_core.geodesic_step(err, params.core()))


def apply_step(commanded: ArrayLike, step: Step) -> F64:
    """The next commanded pose: eq. 12 (rotation accumulated on the commanded orientation),
    eq. 14 (translation accumulated on the commanded position), or both for a twist."""
    return _core.apply_step(pose6(commanded, "commanded"), step.core())


_STRATEGY = {s.label: s for s in _core.Strategy.variants()}
STRATEGIES = tuple(_STRATEGY)


def strategy_name(name: object, key: str = "strategy") -> StrategyName:
    """``name`` as a correction strategy's name (the core's), or a ``ConfigError`` naming
    ``key``: the one check of a strategy's name (``procedure.strategy``, ``--strategy``)."""
    if not isinstance(name, str) or name not in _STRATEGY:
        raise ConfigError(f"{key}: must be one of {', '.join(STRATEGIES)}, got {name!r}")
    return cast(StrategyName, name)


class Strategy:
    """A correction strategy: ``decide(err)`` gives the next step; ``cancel()`` forgets a step
    that was not executed (refused before sending)."""

    def __init__(self, name: str, params: CorrectionParams, lever_m: ArrayLike = (0.0, 0.0, 0.0)):
        self.name = strategy_name(name)
        self.kind = _STRATEGY[name]
        self.params = params
        self._broyden = (
            _core.Broyden(np.asarray(lever_m, dtype=np.float64).tolist(), params.core())
            if self.kind == _core.Strategy.Jacobian
            else None
        )

    def decide(self, err: PoseError, noise: tuple[float, float] | None = None) -> Step:
        """The next step for ``err``; ``noise``: the measurement's standard errors
        ``(position m, rotation rad)`` (see :func:`measurement_noise`), used by ``jacobian`` to
        weigh what each response teaches."""
        if self.kind == _core.Strategy.Paper:
            return paper_step(err, self.params)
        if self.kind == _core.Strategy.Geodesic:
            return geodesic_step(err, self.params)
        assert self._broyden is not None
        return Step.from_core(
            self._broyden.step(
                err,
                self.params.core(),
                None if noise is None else (float(noise[0]), float(noise[1])),
            )
        )

    @property
    def rog_error_deg(self) -> float | None:
        """Strategy jacobian: the angle (deg) of the R_og error it has learnt, else None."""
        if self._broyden is None:
            return None
        return math.degrees(angle_between(self._broyden.rog_error, np.eye(3)))

    def cancel(self) -> None:
        if self._broyden is not None:
            self._broyden.cancel()


def measurement_noise(
    estimate: PoseEstimate, mounting: Mounting, params: CorrectionParams
) -> tuple[float, float]:
    """Standard errors ``(position m, rotation rad)`` of a measurement window's mean.

    The per-frame spread over the effective number of frames of the WMA (weights 1..n:
    ``3n(n+1) / (2(2n+1))``); with the camera on the platform ``c = -R^T t`` also carries the
    rotation's noise times the distance. Never below the core's ``noise_floor`` fraction of the
    thresholds (a tenth): frames of one window share the pose-dependent bias of the detector,
    which averaging does not remove.
    """
    n = max(int(estimate.n_frames), 1)
    n_eff = 3.0 * n * (n + 1) / (2.0 * (2 * n + 1))
    s_t = float(np.max(estimate.std_mm)) / 1000.0 / math.sqrt(n_eff)
    s_r = math.radians(float(np.max(estimate.std_deg))) / math.sqrt(n_eff)
    if mounting == "camera_on_platform":
        s_t = math.hypot(s_t, float(np.linalg.norm(estimate.T_cw[:3, 3])) * s_r)
    floor_p, floor_a = params.core().noise_floor_si()
    return max(s_t, floor_p), max(s_r, floor_a)


def error_metric(err: PoseError, params: CorrectionParams) -> tuple[float, float]:
    """Largest orientation and position errors in units of their thresholds."""
    a = float(np.max(np.abs(np.degrees(err.euler_et)))) / params.threshold_angle_deg
    p = float(np.max(np.abs(err.dc_o))) * 1000.0 / params.threshold_position_mm
    return a, p
