"""Septic (seventh-order) rest-to-rest moves and the 1 ms sampler (paper section 3.3).

The math runs in the Rust core: the straight line and the geodesic of the platform pose
(``R(t) = exp(s(t) log(R_end R_start^T)) R_start``) with IK at every sample, or, with
``space="joint"``, cable lengths interpolated between the IK of both ends. Every sample is checked
against the cable length limits and the workspace box before the first one is given.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from numpy.typing import ArrayLike

from cableref import _core
from cableref.base.arrays import F64, pose6
from cableref.base.checks import bounded, check_fields
from cableref.base.errors import InputError
from cableref.robot.model import Robot

#: Peak values of the septic law's derivatives with respect to tau (docs/DESIGN.md: s' peaks at
#: 35/16).
PEAK_VELOCITY = 35.0 / 16.0
PEAK_ACCELERATION = 84.0 * math.sqrt(5.0) / 25.0
PEAK_JERK = 52.5


@dataclass(frozen=True)
class MotionLimits:
    """Velocity, acceleration and jerk limits of the platform, linear and angular (SI).

    Each default and its bounds are written once, here, and checked when the object is built
    (from a cell's ``[limits]``, from code or from an option alike): far beyond any real cell,
    near enough that no accepted value makes a run hang (a limit near zero is a move that never
    ends). A bad value is a ``ConfigError`` naming ``limits.FIELD``.
    """

    linear_velocity_m_s: float = bounded(0.1, 1e-4, 10.0, lo_closed=True)
    linear_acceleration_m_s2: float = bounded(0.5, 1e-4, 100.0, lo_closed=True)
    linear_jerk_m_s3: float = bounded(5.0, 1e-4, 10_000.0, lo_closed=True)
    angular_velocity_rad_s: float = bounded(math.radians(10.0), 1e-4, 10.0, lo_closed=True)
    angular_acceleration_rad_s2: float = bounded(math.radians(50.0), 1e-4, 100.0, lo_closed=True)
    angular_jerk_rad_s3: float = bounded(math.radians(500.0), 1e-4, 10_000.0, lo_closed=True)

    def __post_init__(self) -> None:
        check_fields(self, "limits")

    @classmethod
    def from_any(cls, value: MotionLimits | dict[str, float] | None) -> MotionLimits:
        if value is None:
            return cls()
        if isinstance(value, MotionLimits):
            return value
        if not isinstance(value, dict):
            raise InputError(f"limits: expected MotionLimits or a dict, got {type(value).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(value) - known)
        if unknown:
            raise InputError(
                f"limits: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})"
            )
        return cls(**value)

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        d = asdict(self)
        return tuple(float(d[f.name]) for f in fields(self))  # type: ignore[return-value]


@dataclass(frozen=True)
class Samples:
    """Batch samples: ``t (N,)``, ``poses (N, 6)``, ``lengths (N, m)``, ``velocities (N, m)``."""

    t: F64
    poses: F64
    lengths: F64
    velocities: F64


@dataclass(frozen=True)
class State:
    """The move at one time: pose (6,), lengths (m,) and cable velocities (m,)."""

    t: float
    pose: F64
    lengths: F64
    velocities: F64


def septic(tau: float) -> tuple[float, float, float, float]:
    """``(s, s', s'', s''')`` of the septic law at ``tau`` in [0, 1]."""
    s = _core.septic(float(tau))
    return (s[0], s[1], s[2], s[3])


class Trajectory:
    """A septic move of ``robot`` from ``start`` to ``end`` (poses ``[x, y, z, a, b, c]``).

    Without ``duration``, the shortest one within ``limits`` (default :class:`MotionLimits`),
    rounded up to whole cycles of ``cycle`` and never below ``min_duration`` (s).
    """

    def __init__(
        self,
        robot: Robot,
        start: ArrayLike,
        end: ArrayLike,
        duration: float | None = None,
        limits: MotionLimits | dict[str, float] | None = None,
        space: str = "operational",
        *,
        min_duration: float = 0.2,
        cycle: float = 0.001,
    ) -> None:
        if not isinstance(robot, Robot):
            raise InputError(f"robot: expected cableref.Robot, got {type(robot).__name__}")
        if duration is not None and limits is not None:
            raise InputError("give either duration or limits, not both")
        self.robot = robot
        self.limits = MotionLimits.from_any(limits)
        self._core = _core.Trajectory(
            robot._core,
            pose6(start, "start"),
            pose6(end, "end"),
            None if duration is None else float(duration),
            self.limits.as_tuple(),
            float(min_duration),
            float(cycle),
            space,
        )

    @property
    def duration(self) -> float:
        """Duration T (s)."""
        return self._core.duration

    @property
    def start(self) -> F64:
        return self._core.start

    @property
    def end(self) -> F64:
        return self._core.end

    @property
    def space(self) -> str:
        return self._core.space

    def __repr__(self) -> str:
        return f"Trajectory(duration={self.duration:.3f} s, space={self.space!r})"

    def profile(self, t: float) -> tuple[float, float, float, float]:
        """``(s, ds/dt, d2s/dt2, d3s/dt3)`` at time ``t``."""
        p = self._core.profile(float(t))
        return (p[0], p[1], p[2], p[3])

    def at(self, t: float, guess: ArrayLike | None = None) -> State:
        """Pose, lengths and cable velocities at time ``t`` (clamped to [0, T])."""
        g = None if guess is None else pose6(guess, "guess")
        pose, lengths, vel = self._core.at(float(t), g)
        return State(t=float(t), pose=pose, lengths=lengths, velocities=vel)

    def check(self, dt: float = 0.001) -> None:
        """Raise TrajectoryError when a sample at cycle ``dt`` leaves the limits."""
        self._core.check(float(dt))

    def sample(self, dt: float = 0.001) -> Samples:
        """Every sample at cycle ``dt`` (0, dt, ..., T), checked against the limits."""
        d = self._core.sample(float(dt))
        return Samples(t=d["t"], poses=d["poses"], lengths=d["lengths"], velocities=d["velocities"])

    def sampler(self, dt: float = 0.001) -> _core.Sampler:
        """Cycle by cycle: iterate ``(t, lengths)``, or ``next_into(out)`` without allocating."""
        return self._core.sampler(float(dt))
