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


@dataclass
class DivergenceWatch:
    """Divergence: the error of the phase being corrected grows k times in a row (in units of
    its threshold). Wobbles at the measurement's floor (up to 3 thresholds) are not divergence:
    they end as a stall."""

    last: tuple[str, float] | None = None
    growing: int = 0

    def update(self, kind: str, delta_m: Any, a_m: float, p_m: float) -> int:
        """Record one decision (its kind and translation) with the errors it was made on; returns
        how many times in a row the phase's error grew."""
        # A twist without translation (geodesic) corrects the orientation only: rotating about P
        # moves P' by the lever arm, and that position error is the next phase's, not divergence.
        phase = "rotate" if kind == "twist" and not any(delta_m) else kind
        metric = {"rotate": a_m, "translate": p_m}.get(phase, max(a_m, p_m))
        last = self.last
        grew = last is not None and last[0] == phase and metric > last[1] and metric > 3.0
        self.growing = self.growing + 1 if grew else 0
        self.last = (phase, metric)
        return self.growing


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
    watch = DivergenceWatch()
    best, best_at = (math.inf, math.inf), 0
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
        if step.kind == "converged":
            return finish("converged", f"converged after {moves} corrections")
        if moves >= proc.max_iterations:
            controller.halt()
            return finish("max_iterations", f"not converged in max_iterations = {moves}")
        growing = watch.update(step.kind, step.delta_m, a_m, p_m)
        # Stall: neither the orientation nor the position error reached a new best in n
        # corrections (each is tracked on its own: while the paper's strategy works on the
        # orientation, the position error stays where it is, and that is no stall).
        if a_m < best[0] or p_m < best[1]:
            best, best_at = (min(a_m, best[0]), min(p_m, best[1])), moves
        elif moves - best_at >= proc.stall_iterations:
            controller.halt()
            return finish(
                "stalled",
                f"no progress in {proc.stall_iterations} corrections (best errors "
                f"{best[0]:.2f} and {best[1]:.2f} thresholds in orientation and position): the "
                "measurement's floor is above the thresholds",
            )
        if growing >= proc.divergence_iterations:
            msg = f"diverging: the {step.kind} error grew {growing} times in a row"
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
