"""The look-and-move loop (paper sections 3 and 4.3): measure, error, decide, correct, move, settle.

Python orchestrates measurement, timing and I/O; the error algebra (eqs. 6 to 9) and the
correction law (eqs. 10 to 15) run in the Rust core. Safety: every command is planned as a checked
septic trajectory before anything is sent; corrections are saturated, and their total is bounded
by the envelope (``max_total_correction_mm`` / ``_deg`` from the start pose); the loop stops on
divergence (and returns to where it started), on the iteration budget, on the overall timeout and
when the pattern is lost.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref import _core
from cableref.base.arrays import F64
from cableref.base.clock import Clock
from cableref.base.domain import HaltResult, Mounting
from cableref.base.errors import DeviceError, InputError, ProcedureError, TrajectoryError
from cableref.base.signals import deferred_signals
from cableref.camera.base import FrameSource
from cableref.procedure.config import ProcedureConfig
from cableref.procedure.controller import (
    Controller,
    MoveAfterStop,
    approach_legs,
    guarded,
    plan_move,
)
from cableref.procedure.correction import (
    Step,
    Strategy,
    apply_step,
    error_metric,
    measurement_noise,
)
from cableref.procedure.log import RunLog
from cableref.procedure.measure import (
    Measurement,
    MeasurementStopped,
    NotStill,
    StillSettle,
    measure_window,
)

#: Called with the loop's measure and end records as they are written (the command line's
from cableref.procedure.recording import record_target
from cableref.procedure.records import (
    CommandRecord,
    DivergedRecord,
    EndRecord,
    MeasureRecord,
    MovedRecord,
    ReturnedRecord,
    ReturnRefusedRecord,
    StartRecord,
)
from cableref.procedure.result import (
    Incident,
    ReferenceResult,
    RunStatus,
    error_dict,
    halt_result,
    halting_on_error,
    incident_of,
)
from cableref.procedure.rig import Rig
from cableref.procedure.stop import StopRequest
from cableref.procedure.targets import Target
from cableref.robot.rotation import (
    PoseError,
    euler_from_matrix,
    matrix_from_euler,
    pose_error,
)
from cableref.robot.trajectory import MotionLimits, Trajectory
from cableref.vision import PoseSource

#: progress lines).
Progress = Callable[[MeasureRecord | EndRecord], None]
#: Asked before every move with the correction and its checked trajectory: True sends it, False
#: ends the run with status ``declined`` (``--confirm``).
Confirm = Callable[[Step, Trajectory], bool]


def measure(
    rig: Rig,
    *,
    fresh_after: float | None = None,
    still: StillSettle | None = None,
    stop_requested: Callable[[], bool] | None = None,
) -> Measurement:
    """One measurement phase of ``rig`` with its procedure settings; settle_mode "timestamps"
    refuses frames without capture stamps (``ConfigError``), and ``still`` (settle_mode
    "still") starts the window once the pose holds still."""
    proc = rig.proc
    f = proc.early_stop_fraction
    return measure_window(
        rig.source,
        rig.sensor,
        rig.clock,
        window_s=proc.window_s,
        mounting=rig.mounting,
        min_frames=proc.min_frames,
        max_reprojection_px=proc.max_reprojection_px,
        frame_timeout_s=proc.frame_timeout_s,
        fresh_after=fresh_after,
        fallback_settle_s=proc.settle_s,
        early_stop=(f * proc.threshold_position_mm, f * proc.threshold_angle_deg)
        if f > 0
        else None,
        require_stamps=proc.settle_mode == "timestamps",
        still=still,
        stop_requested=stop_requested,
    )


def run_reference(
    target: Target,
    rig: Rig,
    *,
    R_og: ArrayLike,
    log: RunLog,
    progress: Progress | None = None,
    stop: StopRequest | None = None,
    dry_run: bool = False,
    confirm: Confirm | None = None,
) -> ReferenceResult:
    """Bring the measured relative pose back to ``target`` on ``rig`` (the paper's procedure,
    or the strategy of ``rig.proc``).

    Every way the run ends writes the log's ``end`` record: the stops the supervisor decides, and
    any exception inside the loop (a lost link, a camera failure, Ctrl-C), which first halts the
    controller and then propagates.

    ``stop``: checked before every step and during the settle waits; once requested, the loop
    halts the controller and ends with status ``halted``.

    ``dry_run``: measure, compute and check the first correction and its trajectory (the limits,
    the envelope), log it as a ``command`` record and end with status ``dry_run``; nothing is
    sent. ``confirm``: asked before every move; False ends the run with status ``declined``.

    ``rig.camera_latency_s`` (settle_mode "still"): how long the camera's image lags behind the
    platform (``cableref camera latency``); None (not measured): ``proc.settle_s``, the time the
    fixed settle trusts to be longer than the camera's delay. A settle_mode "timestamps" with a
    camera whose frames carry no capture stamps is refused (``ConfigError``) at the first frame,
    before anything moves."""
    sensor, mounting, proc = rig.sensor, rig.mounting, rig.proc
    if target.mounting != mounting:
        raise InputError(
            f"target {target.name!r} was recorded with mounting {target.mounting!r}, "
            f"this cell has {mounting!r}"
        )
    if target.pattern.startswith("scene") != sensor.needs_reference:
        raise InputError(
            f"target {target.name!r} was recorded with pattern {target.pattern!r}, this cell "
            f"has {sensor.pattern.canonical_spec!r}"
        )
    R = np.asarray(R_og, dtype=np.float64)
    latency_s = rig.camera_latency_s
    return _Referencing(
        target,
        guarded(rig.controller, stop),
        rig.source,
        sensor.with_reference(target.extra.get("scene")),
        rig.clock,
        proc,
        rig.limits,
        R,
        mounting,
        log,
        progress,
        stop,
        dry_run=dry_run,
        confirm=confirm,
        latency_s=proc.settle_s if latency_s is None else float(latency_s),
    ).run()


@dataclass
class _Referencing:
    """One referencing run: the loop orchestrates (measure, decide, move, settle); the decisions
    are the core's (the correction law, eqs. 10 to 15, and the supervisor's stop/go)."""

    target: Target
    controller: Controller
    source: FrameSource
    sensor: PoseSource
    clock: Clock
    proc: ProcedureConfig
    limits: MotionLimits
    R_og: F64
    mounting: Mounting
    log: RunLog
    progress: Progress | None
    stop: StopRequest | None = None
    dry_run: bool = False
    confirm: Confirm | None = None
    moves: int = 0
    history: list[MeasureRecord] = field(default_factory=list)
    err: PoseError | None = None
    #: settle_mode "still": the camera's latency (s).
    latency_s: float = 2.0
    #: settle_mode "timestamps": the capture time the next window's frames must be taken after.
    fresh_after: float | None = None
    #: settle_mode "still": frames arriving before this time are not counted (move end + latency).
    still_after: float | None = None
    #: The per-frame spread (mm, deg; camera axes) of the last window.
    noise: tuple[F64, F64] = field(default_factory=lambda: (np.zeros(3), np.zeros(3)))
    ended: bool = False

    def __post_init__(self) -> None:
        proc = self.proc
        self.params = proc.correction
        self.t0 = self.clock.now()
        self.start = self.controller.commanded_pose()
        lever_o = matrix_from_euler(self.start[3:]) @ np.asarray(proc.lever_guess_m, np.float64)
        self.strategy = Strategy(proc.strategy, self.params, lever_m=lever_o)
        # The one stop/go decision, in the core: converged, the budget, divergence by phase,
        # a stall, the timeout, the envelope, and the status of every incident reported to it.
        self.supervisor = _core.Supervisor(
            max_iterations=proc.max_iterations,
            divergence_iterations=proc.divergence_iterations,
            stall_iterations=proc.stall_iterations,
            timeout_s=proc.timeout_s,
            max_total_correction_mm=proc.max_total_correction_mm,
            max_total_correction_deg=proc.max_total_correction_deg,
        )
        # The commanded pose as last confirmed: the end record's when the link is gone.
        self.last_commanded = self.start.copy()
        # What each measurement phase runs on (the sensor bound to the target's reference).
        self.rig = Rig(
            self.controller, self.source, self.sensor, self.clock, proc, self.limits, self.mounting
        )

    def run(self) -> ReferenceResult:
        self.log.write(
            StartRecord(
                target=self.target.name,
                commanded=tuple(self.start.tolist()),
                strategy=self.proc.strategy,
                params=dict(self.params.__dict__),
            )
        )
        try:
            while True:
                res = self._iteration()
                if res is not None:
                    return res
        except BaseException as exc:
            if not self.ended:
                self._halt_after(exc)
            raise

    def _halt_after(self, exc: BaseException) -> None:
        """Halt the controller and write the end record for a run that ``exc`` ended; neither
        may hide ``exc``, and a second Ctrl-C or SIGTERM meanwhile is deferred, not raised, so
        that it cannot skip the halt."""
        with deferred_signals():
            halt: HaltResult = "timed_out"
            try:
                halt = self._halt()
            except Exception as halt_exc:  # noqa: BLE001 - the halt is attempted; exc matters
                exc.add_note(f"halting the controller failed too: {halt_exc}")
            try:
                status = self.supervisor.on_incident(incident_of(exc))
                self._finish(status, f"{type(exc).__name__}: {exc}", halt=halt, error=str(exc))
            except Exception as log_exc:  # noqa: BLE001
                exc.add_note(f"writing the end record failed too: {log_exc}")

    def _iteration(self) -> ReferenceResult | None:
        """One measure-decide-move cycle; the result when the run ends here. Every stop or go
        is the supervisor's: the loop asks it at each gate and reports what happened."""
        proc, controller = self.proc, self.controller
        if self._stop_requested():
            return self._halted()
        if self.supervisor.timed_out(self.clock.now() - self.t0):
            return self._stop(
                RunStatus.Timeout, f"not converged within timeout_s = {proc.timeout_s} s"
            )
        try:
            m = measure(
                self.rig,
                fresh_after=self.fresh_after,
                still=self._still(),
                stop_requested=self._stop_requested if self.stop is not None else None,
            )
        except MeasurementStopped:
            return self._halted()
        except NotStill as exc:
            return self._stop(self.supervisor.on_incident(Incident.NotStill), str(exc))
        except ProcedureError as exc:
            return self._stop(self.supervisor.on_incident(Incident.PatternLost), str(exc))
        self.noise = (m.estimate.std_mm, m.estimate.std_deg)
        err = pose_error(self.R_og, m.R_gp, self.target.R, m.c, self.target.c)
        self.err = err
        step = self.strategy.decide(err, measurement_noise(m.estimate, self.mounting, self.params))
        self._record(m, err, step)
        a_m, p_m = error_metric(err, self.params)
        verdict = self.supervisor.decide(self.moves, step.core(), a_m, p_m)
        if verdict.status is not None:
            return self._verdict(verdict, step)
        if self._stop_requested():
            return self._halted()
        new_cmd = apply_step(controller.commanded_pose(), step)
        breach = self.supervisor.check_envelope(self.start, new_cmd)
        if breach is not None:
            self.strategy.cancel()
            return self._stop(
                RunStatus.Envelope,
                f"correction refused before sending: {_envelope_text(breach, proc)}",
            )
        try:
            traj = plan_move(controller, new_cmd, limits=self.limits, min_duration=proc.min_move_s)
            legs = approach_legs(
                controller,
                traj,
                proc.approach_mm / 1000.0,
                proc.approach_direction,
                limits=self.limits,
                min_duration=proc.min_move_s,
            )
        except TrajectoryError as exc:
            self.strategy.cancel()
            return self._stop(
                self.supervisor.on_incident(Incident.PlanRefused),
                f"correction refused before sending: {exc}",
            )
        if self.dry_run:
            return self._dry_run(traj, step)
        if self.confirm is not None and not self.confirm(step, traj):
            self.strategy.cancel()
            # Nothing is moving (the last move was waited for): no halt needed.
            return self._finish(
                self.supervisor.on_incident(Incident.Declined),
                f"declined before sending: {step.describe()}",
            )
        try:
            self._move(traj, step, legs)
        except MoveAfterStop:
            return self._halted()  # a stop requested since the check above: nothing was sent
        return None

    def _verdict(self, verdict: _core.Verdict, step: Step) -> ReferenceResult:
        """End the run as the supervisor's per-iteration decision says (not ``Continue``)."""
        status = verdict.status
        if status == RunStatus.Converged:
            return self._finish(status, f"converged after {self.moves} corrections")
        if status == RunStatus.MaxIterations:
            return self._stop(status, f"not converged in max_iterations = {self.moves}")
        if status == RunStatus.Stalled:
            assert verdict.best is not None
            best = verdict.best
            return self._stop(
                status,
                f"no progress in {self.proc.stall_iterations} corrections (best errors "
                f"{best[0]:.2f} and {best[1]:.2f} thresholds in orientation and position): the "
                "measurement's floor is above the thresholds",
            )
        assert status == RunStatus.Diverged, status
        msg = f"diverging: the {step.kind} error grew {verdict.growing} times in a row"
        self.log.write(DivergedRecord(message=msg))
        _return_to(self.controller, self.start, self.limits, self.proc, self.clock, self.log)
        return self._finish(status, msg + "; returned to the start pose")

    def _still(self) -> StillSettle | None:
        """settle_mode "still" after a move: the settle of the next window, with the sensor's
        noise as the target recorded it (per frame, 1 sigma), else as this run's last window
        measured it."""
        if self.still_after is None:
            return None
        mm, deg = self.target.noise or self.noise
        return StillSettle(
            after=self.still_after,
            noise_mm=(float(mm[0]), float(mm[1]), float(mm[2])),
            noise_deg=(float(deg[0]), float(deg[1]), float(deg[2])),
            frames=self.proc.still_frames,
            timeout_s=self.proc.still_timeout_s,
        )

    def _dry_run(self, traj: Trajectory, step: Step) -> ReferenceResult:
        """The first correction, planned and checked, logged and reported; nothing is sent."""
        self.strategy.cancel()
        planned = {
            "iteration": self.moves,
            "start": np.asarray(traj.start, np.float64).tolist(),
            "end": np.asarray(traj.end, np.float64).tolist(),
            "duration_s": traj.duration,
            "step": step.to_dict(),
            "describe": step.describe(),
        }
        self.log.write(
            CommandRecord(
                iteration=self.moves,
                start=tuple(planned["start"]),
                end=tuple(planned["end"]),
                duration_s=traj.duration,
                step=planned["step"],
                dry_run=True,
                describe=planned["describe"],
            )
        )
        return self._finish(
            self.supervisor.on_incident(Incident.DryRunPlanned),
            f"dry run: would send {step.describe()} ({traj.duration:.2f} s move); nothing sent",
            planned=planned,
        )

    def _record(self, m: Measurement, err: PoseError, step: Step) -> None:
        e = error_dict(err)
        rec = self.log.write(
            MeasureRecord(
                iteration=self.moves,
                euler_et_deg=tuple(e["euler_et_deg"]),
                dc_o_mm=tuple(e["dc_o_mm"]),
                c_m=tuple(m.c.tolist()),
                euler_gp_deg=tuple(np.degrees(euler_from_matrix(m.R_gp)).tolist()),
                std_mm=tuple(m.estimate.std_mm.tolist()),
                std_deg=tuple(m.estimate.std_deg.tolist()),
                n_frames=int(m.estimate.n_frames),
                t_called=float(m.t_called),
                t_start=float(m.t_start),
                t_end=float(m.t_end),
                step=step.to_dict(),
                commanded=tuple(self.controller.commanded_pose().tolist()),
                settle=m.settle.to_dict() if m.settle is not None else None,
            )
        )
        assert isinstance(rec, MeasureRecord)
        self.history.append(rec)
        if self.progress:
            self.progress(rec)

    def _move(self, traj: Trajectory, step: Step, legs: list[Trajectory] | None = None) -> None:
        """Send the checked move (as ``legs``: a final approach from one side), wait for it,
        then settle (a fixed time; by the camera's capture stamps: the next window skips the
        frames taken before the move ended; or still: the camera's latency here, and the next
        window waits for the pose to hold still)."""
        proc, clock = self.proc, self.clock
        self.log.write(
            CommandRecord(
                iteration=self.moves,
                start=tuple(np.asarray(traj.start, np.float64).tolist()),
                end=tuple(np.asarray(traj.end, np.float64).tolist()),
                duration_s=traj.duration,
                step=step.to_dict(),
            )
        )
        t_move = clock.now()
        for leg in legs or [traj]:
            self.controller.move_along(leg)
            self.controller.wait_idle(leg.duration + proc.frame_timeout_s)
        t_moved = clock.now()
        self.last_commanded = np.asarray(traj.end, dtype=np.float64).copy()
        self.moves += 1
        if proc.settle_mode == "timestamps":
            self.fresh_after = clock.now() + proc.vibration_settle_s
        elif proc.settle_mode == "still":
            self.still_after = clock.now() + self.latency_s
            if self.stop is not None:
                self.stop.sleep(clock, self.latency_s)
            else:
                clock.sleep(self.latency_s)
        elif self.stop is not None:
            self.stop.sleep(clock, proc.settle_s)
        else:
            clock.sleep(proc.settle_s)
        self.log.write(
            MovedRecord(
                iteration=self.moves,
                t_move=t_move,
                t_moved=t_moved,
                duration_s=sum(leg.duration for leg in legs or [traj]),
                settled_at=clock.now(),
            )
        )

    def _stop_requested(self) -> bool:
        return self.stop is not None and self.stop.requested

    def _halted(self) -> ReferenceResult:
        assert self.stop is not None
        return self._stop(
            self.supervisor.on_incident(Incident.StopRequested), f"halted: {self.stop.reason}"
        )

    def _stop(self, status: RunStatus, message: str) -> ReferenceResult:
        """A safety stop: halt the controller, then end the run."""
        return self._finish(status, message, halt=self._halt())

    def _halt(self) -> HaltResult:
        """Halt the controller; after a stop request whose requester halted it already (the
        live view's HALT), the end record says how that halt went, not this one's
        ``not_needed``."""
        halt = halt_result(self.controller.halt())
        earlier = self.stop.halt if self.stop is not None else None
        return earlier if halt == "not_needed" and earlier is not None else halt

    def _final_commanded(self) -> F64:
        try:
            return self.controller.commanded_pose()
        except DeviceError:
            # A lost link must not cost the end record: the last pose the controller confirmed.
            return self.last_commanded.copy()

    def _finish(
        self,
        status: RunStatus,
        message: str,
        *,
        halt: HaltResult = "not_needed",
        planned: dict[str, Any] | None = None,
        error: str | None = None,
    ) -> ReferenceResult:
        self.ended = True
        res = ReferenceResult(
            status=status,
            iterations=self.moves,
            message=message,
            start_pose=self.start,
            final_commanded=self._final_commanded(),
            elapsed_s=self.clock.now() - self.t0,
            final_error=error_dict(self.err) if self.err is not None else {},
            history=self.history,
            learned_rog_error_deg=self.strategy.rog_error_deg,
            halt=halt,
            dry_run=self.dry_run,
            planned=planned,
        )
        end = self.log.write(res.end_record(error=error))
        assert isinstance(end, EndRecord)
        if self.progress:
            self.progress(end)
        return res


def _envelope_text(breach: _core.EnvelopeBreach, proc: ProcedureConfig) -> str:
    """Which bound of the envelope a correction is past, with its distance from the start pose
    and the limit, in the cell's units."""
    if breach.quantity == "position":
        return (
            f"{breach.distance * 1000.0:.3f} mm from the start pose, past "
            f"max_total_correction_mm = {proc.max_total_correction_mm:g}"
        )
    return (
        f"{math.degrees(breach.distance):.4f} deg from the start pose, past "
        f"max_total_correction_deg = {proc.max_total_correction_deg:g}"
    )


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
        log.write(ReturnRefusedRecord(message=str(exc)))
        return
    controller.move_along(traj)
    controller.wait_idle(traj.duration + proc.frame_timeout_s)
    log.write(ReturnedRecord(pose=tuple(np.asarray(pose, np.float64).tolist())))


__all__ = [
    "Confirm",
    "Incident",
    "Progress",
    "ReferenceResult",
    "RunStatus",
    "error_dict",
    "halt_result",
    "halting_on_error",
    "measure",
    "record_target",
    "run_reference",
]
