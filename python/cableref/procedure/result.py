"""How a referencing run ends: the result (:class:`ReferenceResult`, its end record), the core's
statuses, and the end of a run that an exception stops outside the loop
(:func:`halting_on_error`: the R_og probes, a demo's perturbation)."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cableref import _core
from cableref.base.arrays import F64
from cableref.base.clock import Clock
from cableref.base.domain import HALT_RESULTS, HaltResult
from cableref.base.errors import DeviceError, ProcedureError
from cableref.base.signals import Interrupted, deferred_signals
from cableref.procedure.controller import Controller, MoveAfterStop
from cableref.procedure.log import RunLog
from cableref.procedure.records import EndRecord, MeasureRecord
from cableref.robot.rotation import PoseError

#: Called with the loop's measure and end records as they are written (the command line's

#: How a run ended: the core's one list of statuses (``_core.RunStatus``; its ``label`` is what
#: the log and the JSON say). The supervisor decides each (``procedure.run._Referencing``).
RunStatus = _core.RunStatus
#: What the loop reports to the supervisor: an event outside the per-iteration decision.
Incident = _core.Incident


@dataclass
class ReferenceResult:
    """How a referencing run ended."""

    status: RunStatus
    iterations: int
    message: str
    start_pose: F64
    final_commanded: F64
    elapsed_s: float
    final_error: dict[str, list[float]] = field(default_factory=dict)
    #: The measurements of the run, as logged.
    history: list[MeasureRecord] = field(default_factory=list)
    #: Strategy jacobian: the angle of the R_og error it learnt from the responses (deg).
    learned_rog_error_deg: float | None = None
    #: How the controller's halt at the end went (``not_needed`` when the run ended at rest).
    halt: HaltResult = "not_needed"
    #: A dry run: nothing was sent; ``planned`` is the correction it would have sent first.
    dry_run: bool = False
    planned: dict[str, Any] | None = None

    @property
    def converged(self) -> bool:
        return self.status.converged

    def end_record(self, *, phase: str = "", error: str | None = None) -> EndRecord:
        """The log's end record of this result (``phase`` and ``error``: a run that an exception
        ended outside the loop, and the exception's text)."""
        d = self.to_dict()
        return EndRecord(
            halt=self.halt,
            status=self.status,
            converged=self.converged,
            iterations=self.iterations,
            message=self.message,
            start_pose=tuple(d["start_pose"]),
            final_commanded=tuple(d["final_commanded"]),
            elapsed_s=float(self.elapsed_s),
            final_error=self.final_error,
            dry_run=self.dry_run,
            moves_sent=self.iterations,
            planned=self.planned,
            learned_rog_error_deg=self.learned_rog_error_deg,
            phase=phase,
            error=error,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status.label,
            "converged": self.converged,
            "iterations": self.iterations,
            "message": self.message,
            "start_pose": self.start_pose.tolist(),
            "final_commanded": self.final_commanded.tolist(),
            "elapsed_s": self.elapsed_s,
            "final_error": self.final_error,
            "halt": self.halt,
            "dry_run": self.dry_run,
            "moves_sent": self.iterations,
            **({"planned": self.planned} if self.planned is not None else {}),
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


def halt_result(value: object) -> HaltResult:
    """A controller's ``halt()`` return as a :data:`HaltResult`; a controller written before
    ``halt()`` reported anything (it returns None) stopped as far as it knows."""
    if value is None:
        return "acknowledged"
    if value not in HALT_RESULTS:
        raise ProcedureError(
            f"controller.halt(): returned {value!r}, expected one of {', '.join(HALT_RESULTS)}"
        )
    return value


@contextlib.contextmanager
def halting_on_error(
    controller: Controller,
    log: RunLog | None = None,
    *,
    clock: Clock | None = None,
    phase: str = "",
) -> Iterator[None]:
    """Moves outside the loop (probe moves, a demo's perturbation) end like the loop's: an
    exception halts the controller (shielded from a second Ctrl-C or SIGTERM) before it
    propagates, and with ``log`` the run's ``end`` record says how (its status by the exception,
    ``halt``, ``phase``: what the run was doing), unless the log has one already."""
    start: F64 | None = None
    t0 = 0.0
    if log is not None:
        start = np.asarray(controller.commanded_pose(), dtype=np.float64).copy()
        t0 = clock.now() if clock is not None else 0.0
    try:
        yield
    except BaseException as exc:
        end_after(exc, log, controller=controller, clock=clock, phase=phase, start=start, t0=t0)
        raise


def end_after(
    exc: BaseException,
    log: RunLog | None,
    *,
    controller: Controller | None = None,
    clock: Clock | None = None,
    phase: str = "",
    start: F64 | None = None,
    t0: float | None = None,
) -> None:
    """The end of a run that ``exc`` ends outside the loop: halt ``controller`` (when there is
    one) and write the log's ``end`` record unless it has one (its status by the exception,
    ``halt``, ``phase``; ``start``: the commanded pose when the phase began, else the current
    one). Shielded from a second Ctrl-C or SIGTERM; a failure of either is a note on ``exc``,
    never hiding it."""
    if log is not None and any(isinstance(r, EndRecord) for r in log.records):
        return  # the loop (or an inner phase) ended the run: halted, and said so
    with deferred_signals():
        halt: HaltResult = "not_needed"
        if controller is not None:
            halt = "timed_out"
            try:
                halt = halt_result(controller.halt())
            except Exception as halt_exc:  # noqa: BLE001 - exc is what matters
                exc.add_note(f"halting the controller failed too: {halt_exc}")
        if log is None:
            return
        try:
            final = _commanded(controller, start)
            res = ReferenceResult(
                status=incident_of(exc).status,
                iterations=0,
                message=f"{phase + ': ' if phase else ''}{type(exc).__name__}: {exc}",
                start_pose=final if start is None else start,
                final_commanded=final,
                elapsed_s=(clock.now() - t0) if clock is not None and t0 is not None else 0.0,
                halt=halt,
            )
            log.write(res.end_record(phase=phase, error=str(exc)))
        except Exception as log_exc:  # noqa: BLE001
            exc.add_note(f"writing the end record failed too: {log_exc}")


def _commanded(controller: Controller | None, start: F64 | None) -> F64:
    """The controller's commanded pose; a lost link (or no controller) must not cost the end
    record: then the start pose, or zeros when that is unknown too."""
    fallback = np.zeros(6) if start is None else start
    if controller is None:
        return fallback
    try:
        return np.asarray(controller.commanded_pose(), dtype=np.float64)
    except DeviceError:
        return fallback


def incident_of(exc: BaseException) -> _core.Incident:
    """What ended a run that ``exc`` ended, by the exception's class (no message is read)."""
    if isinstance(exc, MoveAfterStop):
        return Incident.StopRequested
    if isinstance(exc, Interrupted | KeyboardInterrupt | SystemExit):
        return Incident.Interrupted
    if isinstance(exc, DeviceError):
        return Incident.LinkLost
    return Incident.Error


__all__ = [
    "Incident",
    "ReferenceResult",
    "RunStatus",
    "error_dict",
    "halt_result",
    "end_after",
    "halting_on_error",
    "incident_of",
]
