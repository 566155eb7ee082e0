"""Reference a cell and write its report: the one workflow the CLI, the demos and the tests share.

A run is a directory: its log (``log.jsonl``, one JSON record per line, flushed as written), and
after the run the report (``convergence.png``, ``summary.json``, ``report.html``). Within a run,
``R_og`` is optionally estimated from probe moves first (``--estimate-rog``), then the procedure
runs. The report is written when the run's block ends, however it ends, so a run that stopped on
an error still leaves its record.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from cableref.app.runtime import CellRuntime
from cableref.base.arrays import F64
from cableref.base.clock import Clock
from cableref.base.signals import deferred_signals
from cableref.procedure.log import Event, RunLog
from cableref.procedure.rog import RogEstimate, estimate_rog
from cableref.procedure.run import Progress, ReferenceResult, halting_on_error, run_reference
from cableref.procedure.targets import Target
from cableref.reports import write_report


@dataclass
class ReferencingRun:
    """One run directory of a cell: its log, and the R_og estimate and result once they are in."""

    run_dir: Path
    log: RunLog
    rog_estimate: RogEstimate | None = None
    result: ReferenceResult | None = None
    report: dict[str, Path] = field(default_factory=dict)

    def estimate_rog(
        self,
        rt: CellRuntime,
        extra: Callable[[RogEstimate], Mapping[str, object]] | None = None,
    ) -> RogEstimate:
        """``R_og`` from probe moves (Kabsch) at the current pose, logged as ``rog_estimate``
        with the fields ``extra`` gives (the demo adds its error against the simulator's truth)."""
        cfg = rt.config
        with halting_on_error(rt.controller):
            est = estimate_rog(
                rt.controller,
                rt.source,
                rt.sensor,
                rt.clock,
                proc=cfg.procedure,
                limits=cfg.limits,
                mounting=cfg.mounting,
            )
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
    ) -> ReferenceResult:
        """Run the procedure to ``target`` with ``R_og`` (default: the estimate when there is one,
        else the runtime's)."""
        cfg = rt.config
        if R_og is None:
            R_og = self.rog_estimate.R_og if self.rog_estimate is not None else rt.R_og
        self.result = run_reference(
            target,
            rt.controller,
            rt.source,
            rt.sensor,
            rt.clock,
            proc=cfg.procedure,
            limits=cfg.limits,
            R_og=R_og,
            mounting=cfg.mounting,
            log=self.log,
            progress=progress,
        )
        return self.result


@contextmanager
def referencing_run(
    run_dir: Path, clock: Clock, *, report: bool = True
) -> Iterator[ReferencingRun]:
    """Open ``run_dir`` (created) with its log on ``clock``; when the block ends, close the log
    and, with ``report``, write the report into ``run.report``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    with RunLog(run_dir / "log.jsonl", clock=clock) as log:
        run = ReferencingRun(run_dir, log)
        try:
            yield run
        except BaseException:
            log.close()
            if report and log.records:
                # The record of a run that failed still matters; a report that cannot be drawn
                # must not hide why the run failed, and a second Ctrl-C must not skip it.
                with deferred_signals(), contextlib.suppress(Exception):
                    run.report = write_report(run_dir)
            raise
    if report:
        run.report = write_report(run_dir)


def reference_cell(
    runtime: CellRuntime,
    target: Target,
    run_dir: Path,
    *,
    estimate: bool = False,
    progress: Progress | None = None,
    on_estimate: Callable[[RogEstimate], None] | None = None,
    report: bool = True,
) -> ReferencingRun:
    """Reference ``runtime``'s cell to ``target`` in ``run_dir``: optionally estimate ``R_og``
    first (``on_estimate`` sees it before the procedure starts), then run the procedure, then
    write the report."""
    with referencing_run(run_dir, runtime.clock, report=report) as run:
        if estimate:
            est = run.estimate_rog(runtime)
            if on_estimate is not None:
                on_estimate(est)
        run.reference(runtime, target, progress=progress)
    return run


__all__ = ["ReferencingRun", "reference_cell", "referencing_run"]
