"""Reference a cell and write its report: the one workflow the CLI, the demos and the tests share.

A run is a directory: its log (``log.jsonl``, one JSON record per line, flushed as written), and
after the run the report (``convergence.png``, ``summary.json``, ``report.html``). Within a run,
``R_og`` is optionally estimated from probe moves first (``--estimate-rog``), then the procedure
runs. The report is written when the run's block ends, however it ends, so a run that stopped on
an error still leaves its record.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from cableref.app.runtime import CellRuntime
from cableref.base.arrays import F64
from cableref.base.clock import Clock
from cableref.base.errors import InputError, ProcedureError, StorageError
from cableref.base.files import check_writable
from cableref.base.signals import deferred_signals
from cableref.procedure.controller import Controller
from cableref.procedure.log import Event, RunLog
from cableref.procedure.result import end_after
from cableref.procedure.rog import RogEstimate, estimate_rog
from cableref.procedure.run import (
    Confirm,
    Progress,
    ReferenceResult,
    halting_on_error,
    run_reference,
)
from cableref.procedure.stop import StopRequest
from cableref.procedure.targets import Target
from cableref.reports import write_report


class RunWatcher(Protocol):
    """Something that watches a run beside the loop and may ask it to stop (the live view of
    :mod:`cableref.ui`). ``attach`` sees the runtime, the target and the run's log before the
    procedure starts and returns the runtime the procedure is to use (the same cell, with its
    camera and pose sensor shared with the watcher); ``stop`` is passed to the loop."""

    @property
    def stop(self) -> StopRequest: ...

    def attach(self, rt: CellRuntime, target: Target, log: RunLog) -> CellRuntime: ...


@dataclass
class ReferencingRun:
    """One run directory of a cell: its log, and the R_og estimate and result once they are in."""

    run_dir: Path
    log: RunLog
    rog_estimate: RogEstimate | None = None
    result: ReferenceResult | None = None
    report: dict[str, Path] = field(default_factory=dict)
    #: Why the report could not be written (a full disk), or None: the run's outcome stands.
    report_error: str | None = None
    #: The run's block has ended (and the report been written, or tried).
    ended: bool = False
    #: What the run is doing (the end record's ``phase`` when an exception ends it outside the
    #: loop), and the controller that such an end halts (None: nothing that moves yet).
    phase: str = "start-up"
    controller: Controller | None = None

    def summary(self, **fields: Any) -> dict[str, Any]:
        """The run's JSON object (what ``reference``, ``home`` and ``demo`` print with
        ``--json``; the demo's ``summary`` record): how it ended
        (:meth:`~cableref.procedure.run.ReferenceResult.to_dict`), the run directory, the
        R_og estimate when one was made, then ``fields`` (a demo's: against the ground truth);
        once the run's block has ended, ``report`` (the HTML report, None when it could not be
        written) and ``report_error`` (why, when it could not)."""
        if self.result is None:
            raise ProcedureError(f"{self.run_dir}: no result yet (the procedure has not run)")
        out: dict[str, Any] = {
            **self.result.to_dict(),
            "run_dir": str(self.run_dir),
            **({"rog_estimate": self.rog_estimate.to_dict()} if self.rog_estimate else {}),
            **fields,
        }
        if self.ended:
            html = self.report.get("report_html")
            out["report"] = None if html is None else str(html)
            if self.report_error is not None:
                out["report_error"] = self.report_error
        return out

    def estimate_rog(
        self,
        rt: CellRuntime,
        extra: Callable[[RogEstimate], Mapping[str, object]] | None = None,
    ) -> RogEstimate:
        """``R_og`` from probe moves (Kabsch) at the current pose, logged as ``rog_estimate``
        with the fields ``extra`` gives (the demo adds its error against the simulator's truth)."""
        with halting_on_error(rt.controller, self.log, clock=rt.clock, phase="rog_estimate"):
            est = estimate_rog(rt.rig, log=self.log)
        self.rog_estimate = est
        self.log.write(Event.ROG_ESTIMATE, **est.to_dict(), **(extra(est) if extra else {}))
        return est

    def reference(
        self,
        rt: CellRuntime,
        target: Target,
        *,
        R_og: F64 | None = None,
        progress: Progress | None = None,
        stop: StopRequest | None = None,
        dry_run: bool = False,
        confirm: Confirm | None = None,
    ) -> ReferenceResult:
        """Run the procedure to ``target`` with ``R_og`` (default: the estimate when there is one,
        else the runtime's); ``stop`` ends it with status ``halted`` once requested; ``dry_run``
        and ``confirm`` as for :func:`~cableref.procedure.run.run_reference`."""
        if R_og is None:
            R_og = self.rog_estimate.R_og if self.rog_estimate is not None else rt.R_og
        self.result = run_reference(
            target,
            rt.rig,
            R_og=R_og,
            log=self.log,
            progress=progress,
            stop=stop,
            dry_run=dry_run,
            confirm=confirm,
        )
        return self.result


@contextmanager
def referencing_run(
    run_dir: Path, clock: Clock, *, report: bool = True
) -> Iterator[ReferencingRun]:
    """Open ``run_dir`` (created) with its log on ``clock``; when the block ends, close the log
    and, with ``report``, write the report into ``run.report``."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # before the log, the recording or any move: one line
        raise StorageError(
            f"{run_dir}: cannot create the run directory ({exc.strerror or exc})"
        ) from None
    check_writable(run_dir / "log.jsonl", "run log", error=StorageError)
    with RunLog(run_dir / "log.jsonl", clock=clock) as log:
        run = ReferencingRun(run_dir, log)
        try:
            yield run
        except BaseException as exc:
            # Every way a run ends writes its end record once the log exists: a signal during
            # the start-up or the recording too (the loop and the probes write their own).
            end_after(exc, log, controller=run.controller, clock=clock, phase=run.phase)
            log.close()
            run.ended = True
            if report and log.records:
                # The record of a run that failed still matters; a report that cannot be drawn
                # must not hide why the run failed, and a second Ctrl-C must not skip it.
                with deferred_signals(), contextlib.suppress(Exception):
                    run.report = write_report(run_dir)
            raise
    run.ended = True
    if report:
        # The log (flushed as written) is the record; a report that does not fit on the disk
        # must not turn a converged run into a failure: a warning for the caller to print.
        try:
            run.report = write_report(run_dir)
        except Exception as exc:  # noqa: BLE001 (whatever broke the report, the run stands)
            run.report_error = f"report not written in {run_dir}: {type(exc).__name__}: {exc}"


def check_dry_run(dry_run: bool, estimate_rog: bool) -> None:
    """A dry run sends nothing: it cannot go with ``--estimate-rog``, whose probes move."""
    if dry_run and estimate_rog:
        raise InputError("--dry-run: sends nothing, and --estimate-rog moves the platform")


def reference_cell(
    runtime: CellRuntime,
    target: Target,
    run_dir: Path,
    *,
    estimate: bool = False,
    progress: Progress | None = None,
    on_estimate: Callable[[RogEstimate], None] | None = None,
    report: bool = True,
    watcher: RunWatcher | None = None,
    dry_run: bool = False,
    confirm: Confirm | None = None,
) -> ReferencingRun:
    """Reference ``runtime``'s cell to ``target`` in ``run_dir``: optionally estimate ``R_og``
    first (``on_estimate`` sees it before the procedure starts), then run the procedure, then
    write the report. ``watcher`` (the live view) is attached before anything moves."""
    check_dry_run(dry_run, estimate)
    reference = target.extra.get("scene")
    if runtime.sensor.needs_reference and reference is not None:
        # the probe moves of --estimate-rog measure against the target's reference view too (a
        # target without one is refused by the procedure, naming its pattern)
        bound = runtime.sensor.with_reference(reference)
        runtime = dataclasses.replace(runtime, sensor=bound)
    with referencing_run(run_dir, runtime.clock, report=report) as run:
        run.controller = runtime.controller
        stop = None
        if watcher is not None:
            runtime = watcher.attach(runtime, target, run.log)
            stop = watcher.stop
            run.controller = runtime.controller
        if estimate:
            est = run.estimate_rog(runtime)
            if on_estimate is not None:
                on_estimate(est)
        run.reference(
            runtime, target, progress=progress, stop=stop, dry_run=dry_run, confirm=confirm
        )
    return run


__all__ = ["ReferencingRun", "RunWatcher", "check_dry_run", "reference_cell", "referencing_run"]
