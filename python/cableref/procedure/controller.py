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

import numpy as np
from numpy.typing import ArrayLike

from cableref.base.arrays import F64, pose6
from cableref.base.domain import HaltResult
from cableref.base.errors import ProcedureError
from cableref.procedure.stop import StopRequest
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


class MoveAfterStop(ProcedureError):
    """A move refused because a stop was requested: after HALT nothing moves again."""


class GuardedController:
    """A controller that refuses every new move once ``stop`` is requested, whoever asks (the
    loop, the R_og probe moves, a demo step): the procedure's HALT guard, for every front end.
    :func:`cableref.procedure.run.run_reference` drives its controller through one whenever it
    is given a stop request; a front end wraps the controller of a whole run (probes included)."""

    def __init__(self, inner: Controller, stop: StopRequest) -> None:
        self.inner = inner
        self.stop = stop

    @property
    def robot(self) -> Robot:
        return self.inner.robot

    def commanded_pose(self) -> F64:
        return self.inner.commanded_pose()

    def move_along(self, trajectory: Trajectory) -> None:
        if self.stop.requested:
            raise MoveAfterStop(f"move refused: {self.stop.reason} (no move after HALT)")
        self.inner.move_along(trajectory)

    def wait_idle(self, timeout_s: float) -> None:
        self.inner.wait_idle(timeout_s)

    def halt(self) -> HaltResult:
        return self.inner.halt()

    def is_idle(self) -> bool:
        return self.inner.is_idle()


def guarded(controller: Controller, stop: StopRequest | None) -> Controller:
    """``controller`` behind the HALT guard of ``stop`` (itself when there is no stop request, or
    when it is guarded by that request already)."""
    if stop is None or (isinstance(controller, GuardedController) and controller.stop is stop):
        return controller
    return GuardedController(controller, stop)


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


def approach_legs(
    controller: Controller,
    traj: Trajectory,
    approach_m: float,
    direction: ArrayLike,
    *,
    limits: MotionLimits | None = None,
    min_duration: float = 0.2,
    cycle: float = 0.001,
) -> list[Trajectory]:
    """The moves that take ``traj``'s place with a final approach from one side: to its end
    less ``approach_m`` along ``direction`` (unit, H_O), then along it to the end; each planned
    and checked at ``cycle`` before anything is sent. ``[traj]`` when ``approach_m`` is 0."""
    if approach_m <= 0:
        return [traj]
    end = pose6(traj.end, "target")
    over = end.copy()
    over[:3] -= approach_m * np.asarray(direction, dtype=np.float64)
    legs = []
    for a, b in ((traj.start, over), (over, end)):
        leg = Trajectory(
            controller.robot, a, b, limits=limits, min_duration=min_duration, cycle=cycle
        )
        leg.check(cycle)
        legs.append(leg)
    return legs


def move_to(
    controller: Controller, target: ArrayLike, *, timeout_s: float = 30.0, **kw: Any
) -> Trajectory:
    """Plan, send and wait for a move to ``target``; returns the trajectory that ran."""
    traj = plan_move(controller, target, **kw)
    controller.move_along(traj)
    controller.wait_idle(timeout_s)
    return traj
