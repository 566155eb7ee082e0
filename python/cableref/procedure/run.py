"""The look-and-move loop (paper sections 3 and 4.3): measure, error, decide, correct, move, settle.

Python orchestrates measurement, timing and I/O; the error algebra (eqs. 6 to 9) and the
correction law (eqs. 10 to 15) run in the Rust core. Safety: every command is planned as a checked
septic trajectory before anything is sent; corrections are saturated; the loop stops on
divergence (and returns to where it started), on the iteration budget, on the overall timeout and
when the pattern is lost.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cableref import _core
from cableref.base.arrays import F64
from cableref.base.clock import Clock
from cableref.base.errors import InputError, ProcedureError, TrajectoryError
from cableref.camera.base import FrameSource
from cableref.procedure.config import ProcedureConfig
from cableref.procedure.controller import Controller, plan_move
from cableref.procedure.correction import Strategy, apply_step, error_metric, measurement_noise
from cableref.procedure.log import RunLog
from cableref.procedure.measure import Measurement, measure_window
from cableref.procedure.targets import Target
from cableref.robot.rotation import PoseError, matrix_from_euler, pose_error
from cableref.robot.trajectory import MotionLimits
from cableref.vision import PoseSensor

Progress = Callable[[dict[str, Any]], None]


@dataclass
class ReferenceResult:
    """How a referencing run ended."""

    status: str  # converged, max_iterations, stalled, diverged, timeout, pattern_lost, limits
    iterations: int
    message: str
    start_pose: F64
    final_commanded: F64
    elapsed_s: float
    final_error: dict[str, list[float]] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)
    #: Strategy jacobian: the angle of the R_og error it learnt from the responses (deg).
    learned_rog_error_deg: float | None = None

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "converged": self.converged,
            "iterations": self.iterations,
            "message": self.message,
            "start_pose": self.start_pose.tolist(),
            "final_commanded": self.final_commanded.tolist(),
            "elapsed_s": self.elapsed_s,
            "final_error": self.final_error,
            **(
                {"learned_rog_error_deg": self.learned_rog_error_deg}
                if self.learned_rog_error_deg is not None
                else {}
            ),
        }


def error_dict(err: PoseError) -> dict[str, list[float]]:
    return {
        "euler_et_deg": [math.degrees(v) for v in err.euler_et],
        "dc_o_mm": [v * 1000.0 for v in err.dc_o],
    }


def measure(
    source: FrameSource,
    sensor: PoseSensor,
    clock: Clock,
    proc: ProcedureConfig,
    mounting: str,
    fresh_after: float | None = None,
) -> Measurement:
    f = proc.early_stop_fraction
    return measure_window(
        source,
        sensor,
        clock,
        window_s=proc.window_s,
        mounting=mounting,
        min_frames=proc.min_frames,
        max_reprojection_px=proc.max_reprojection_px,
        frame_timeout_s=proc.frame_timeout_s,
        fresh_after=fresh_after,
        fallback_settle_s=proc.settle_s,
        early_stop=(f * proc.threshold_position_mm, f * proc.threshold_angle_deg)
        if f > 0
        else None,
    )


def run_reference(
    target: Target,
    controller: Controller,
    source: FrameSource,
    sensor: PoseSensor,
    clock: Clock,
    *,
    proc: ProcedureConfig,
    limits: MotionLimits,
    R_og: Any,
    mounting: str,
    log: RunLog,
    progress: Progress | None = None,
) -> ReferenceResult:
    """Bring the measured relative pose back to ``target`` (the paper's strategy)."""
    if target.mounting != mounting:
        raise InputError(
            f"target {target.name!r} was recorded with mounting {target.mounting!r}, "
            f"this cell has {mounting!r}"
        )
    params = proc.correction
    R_og = np.asarray(R_og, dtype=np.float64)
    t0 = clock.now()
    start = controller.commanded_pose()
    lever_o = matrix_from_euler(start[3:]) @ np.asarray(proc.lever_guess_m, dtype=np.float64)
    strategy = Strategy(proc.strategy, params, lever_m=lever_o)
    log.write(
        "start", target=target.name, commanded=start, strategy=proc.strategy, params=params.__dict__
    )
    moves = 0
    # The one stop/go decision (converged, budget, divergence by phase, stall), in the core.
    supervisor = _core.Supervisor(
        max_iterations=proc.max_iterations,
        divergence_iterations=proc.divergence_iterations,
        stall_iterations=proc.stall_iterations,
    )
    history: list[dict[str, Any]] = []
    err: PoseError | None = None
    fresh_after: float | None = None

    def finish(status: str, message: str) -> ReferenceResult:
        res = ReferenceResult(
            status=status,
            iterations=moves,
            message=message,
            start_pose=start,
            final_commanded=controller.commanded_pose(),
            elapsed_s=clock.now() - t0,
            final_error=error_dict(err) if err is not None else {},
            history=history,
            learned_rog_error_deg=strategy.rog_error_deg,
        )
        log.write("end", **res.to_dict())
        if progress:
            progress({"event": "end", **res.to_dict()})
        return res

    while True:
        if clock.now() - t0 > proc.timeout_s:
            controller.halt()
            return finish("timeout", f"not converged within timeout_s = {proc.timeout_s} s")
        try:
            m = measure(source, sensor, clock, proc, mounting, fresh_after)
        except ProcedureError as exc:
            controller.halt()
            return finish("pattern_lost", str(exc))
        err = pose_error(R_og, m.R_gp, target.R, m.c, target.c)
        step = strategy.decide(err, measurement_noise(m.estimate, mounting, params))
        a_m, p_m = error_metric(err, params)
        rec = {
            "iteration": moves,
            **error_dict(err),
            "c_m": m.c.tolist(),
            "euler_gp_deg": np.degrees(_euler(m.R_gp)).tolist(),
            "std_mm": m.estimate.std_mm.tolist(),
            "std_deg": m.estimate.std_deg.tolist(),
            "n_frames": m.estimate.n_frames,
            "t_start": m.t_start,
            "t_end": m.t_end,
            "step": step.to_dict(),
            "commanded": controller.commanded_pose().tolist(),
        }
        history.append(rec)
        log.write("measure", **rec)
        if progress:
            progress({"event": "measure", **rec, "describe": step.describe()})
        verdict = supervisor.decide(moves, step.core(), a_m, p_m)
        outcome = verdict.outcome
        if outcome == _core.Outcome.Converged:
            return finish("converged", f"converged after {moves} corrections")
        if outcome == _core.Outcome.MaxIterations:
            controller.halt()
            return finish("max_iterations", f"not converged in max_iterations = {moves}")
        if outcome == _core.Outcome.Stalled:
            assert verdict.best is not None
            best = verdict.best
            controller.halt()
            return finish(
                "stalled",
                f"no progress in {proc.stall_iterations} corrections (best errors "
                f"{best[0]:.2f} and {best[1]:.2f} thresholds in orientation and position): the "
                "measurement's floor is above the thresholds",
            )
        if outcome == _core.Outcome.Diverged:
            msg = f"diverging: the {step.kind} error grew {verdict.growing} times in a row"
            log.write("diverged", message=msg)
            _return_to(controller, start, limits, proc, clock, log)
            return finish("diverged", msg + "; returned to the start pose")
        new_cmd = apply_step(controller.commanded_pose(), step)
        try:
            traj = plan_move(controller, new_cmd, limits=limits, min_duration=proc.min_move_s)
        except TrajectoryError as exc:
            strategy.cancel()
            controller.halt()
            return finish("limits", f"correction refused before sending: {exc}")
        log.write(
            "command",
            iteration=moves,
            start=traj.start,
            end=traj.end,
            duration_s=traj.duration,
            step=step.to_dict(),
        )
        t_move = clock.now()
        controller.move_along(traj)
        controller.wait_idle(traj.duration + proc.frame_timeout_s)
        moves += 1
        if proc.settle_mode == "timestamps":
            fresh_after = clock.now() + proc.vibration_settle_s
        else:
            clock.sleep(proc.settle_s)
        log.write(
            "moved",
            iteration=moves,
            t_move=t_move,
            duration_s=traj.duration,
            settled_at=clock.now(),
        )


def _euler(R: F64) -> F64:
    from cableref.robot.rotation import euler_from_matrix

    return euler_from_matrix(R)


def _return_to(
    controller: Controller,
    pose: F64,
    limits: MotionLimits,
    proc: ProcedureConfig,
    clock: Clock,
    log: RunLog,
) -> None:
    try:
        traj = plan_move(controller, pose, limits=limits, min_duration=proc.min_move_s)
    except TrajectoryError as exc:
        controller.halt()
        log.write("return_refused", message=str(exc))
        return
    controller.move_along(traj)
    controller.wait_idle(traj.duration + proc.frame_timeout_s)
    log.write("returned", pose=pose)


def record_target(
    name: str,
    source: FrameSource,
    sensor: PoseSensor,
    clock: Clock,
    controller: Controller,
    *,
    proc: ProcedureConfig,
    mounting: str,
    cell: str = "",
    window_s: float | None = None,
) -> Target:
    """A full measurement phase at the current pose, as a :class:`Target` (not yet stored)."""
    w = proc.window_s if window_s is None else window_s
    m = measure_window(
        source,
        sensor,
        clock,
        window_s=w,
        mounting=mounting,
        min_frames=proc.min_frames,
        max_reprojection_px=proc.max_reprojection_px,
        frame_timeout_s=proc.frame_timeout_s,
    )
    return Target(
        name=name,
        c_m=m.c.tolist(),
        R_gp=m.R_gp.tolist(),
        commanded_pose=controller.commanded_pose().tolist(),
        mounting=mounting,
        pattern=sensor.pattern.canonical_spec,
        camera=sensor.camera.to_dict(),
        spread={
            "std_mm": m.estimate.std_mm.tolist(),
            "std_deg": m.estimate.std_deg.tolist(),
            "reprojection_rms_px": m.estimate.reprojection_rms_px,
        },
        n_frames=m.estimate.n_frames,
        cell=cell,
    )
