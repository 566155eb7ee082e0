"""The controller interface the procedure drives (paper Fig. 5: PC -> PLC/CNC -> drives).

Two implementations: the simulated controller of ``cableref.sim`` (in process, virtual clock)
and the ADS bridge of ``cableref.plc`` (TwinCAT over ADS). Both share these rules:

- every move is a septic :class:`~cableref.robot.trajectory.Trajectory` of the *nominal* robot,
  checked against the cable limits and the workspace before its first sample is sent;
- ``commanded_pose()`` is the controller's commanded pose ``r_d,CNC`` / ``R_OP_d,CNC`` (the pose the
  nominal model believes it is at), which the correction law accumulates on (eqs. 12 and 14);
- every wait has a timeout, and ``halt()`` stops motion at once and says how it went
  (:data:`~cableref.base.domain.HaltResult`): ``"acknowledged"`` (the controller confirmed the
  stop), ``"timed_out"`` (it could not be confirmed in time: the link is gone) or
  ``"not_needed"`` (nothing was moving). It never raises for a lost link.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from numpy.typing import ArrayLike

from cableref.base.arrays import F64, pose6
from cableref.base.domain import HaltResult
from cableref.robot import Robot
from cableref.robot.trajectory import MotionLimits, Trajectory


@runtime_checkable
class Controller(Protocol):
    """What the procedure needs from a motion controller."""

    @property
    def robot(self) -> Robot:
        """The nominal robot the controller runs its IK with."""
        ...

    def commanded_pose(self) -> F64:
        """The commanded pose ``[x, y, z, a, b, c]`` (m, rad) at the end of the last move."""
        ...

    def move_along(self, trajectory: Trajectory) -> None:
        """Start a checked trajectory that begins at the commanded pose; returns once accepted."""
        ...

    def wait_idle(self, timeout_s: float) -> None:
        """Block until the last move has finished; ``CablerefError`` subclass on timeout."""
        ...

    def halt(self) -> HaltResult:
        """Stop any motion now; how it went (never raises for a lost link)."""
        ...

    def is_idle(self) -> bool:
        """True when no move is running."""
        ...


def plan_move(
    controller: Controller,
    target: ArrayLike,
    *,
    duration: float | None = None,
    limits: MotionLimits | None = None,
    min_duration: float = 0.2,
    cycle: float = 0.001,
) -> Trajectory:
    """A septic operational-space move from the commanded pose to ``target``, checked at ``cycle``.

    Raises ``TrajectoryError`` (naming the cable and the time) before anything is sent when a
    sample leaves the limits.
    """
    traj = Trajectory(
        controller.robot,
        controller.commanded_pose(),
        pose6(target, "target"),
        duration=duration,
        limits=limits if duration is None else None,
        min_duration=min_duration,
        cycle=cycle,
    )
    traj.check(cycle)
    return traj


def move_to(
    controller: Controller, target: ArrayLike, *, timeout_s: float = 30.0, **kw: Any
) -> Trajectory:
    """Plan, send and wait for a move to ``target``; returns the trajectory that ran."""
    traj = plan_move(controller, target, **kw)
    controller.move_along(traj)
    controller.wait_idle(timeout_s)
    return traj
