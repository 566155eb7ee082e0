"""A run read back from its ``log.jsonl``: the events sorted by kind (:class:`RunData`), the
per-iteration table and the motion phases, which the summary, the plot and the page share."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cableref.base.errors import InputError
from cableref.procedure.records import (
    CommandRecord,
    DemoRecord,
    EndRecord,
    MeasureRecord,
    MovedRecord,
    NetworkRecord,
    PerturbedRecord,
    Record,
    StartRecord,
    SummaryRecord,
    TargetRecord,
    Unreadable,
    describe_step,
    iter_log,
)

LOG_NAME = "log.jsonl"

_DEFAULT_THRESHOLD_MM = 0.1
_DEFAULT_THRESHOLD_DEG = 0.01


@dataclass
class RunData:
    """The records of one run, sorted by kind."""

    run_dir: Path
    records: list[Record]
    demo: DemoRecord | None = None
    target: TargetRecord | None = None
    perturbed: PerturbedRecord | None = None
    start: StartRecord | None = None
    end: EndRecord | None = None
    summary: SummaryRecord | None = None
    measures: list[MeasureRecord] = field(default_factory=list)
    commands: list[CommandRecord] = field(default_factory=list)
    moves: list[MovedRecord] = field(default_factory=list)
    #: The other records: the network, the R_og estimate, a divergence and the return ...
    incidents: list[Record] = field(default_factory=list)
    #: Lines of the log that are no record of this version (a torn line, an older log's).
    unreadable: list[Unreadable] = field(default_factory=list)

    @property
    def t0(self) -> float:
        """Time origin of the plot and tables: the start of the procedure."""
        if self.start is not None and self.start.t is not None:
            return self.start.t
        if self.measures:
            return self.measures[0].t_start
        return 0.0

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.start.params) if self.start is not None else {}

    @property
    def threshold_mm(self) -> float:
        v = self.start.threshold_mm if self.start is not None else None
        return _DEFAULT_THRESHOLD_MM if v is None else v

    @property
    def threshold_deg(self) -> float:
        v = self.start.threshold_deg if self.start is not None else None
        return _DEFAULT_THRESHOLD_DEG if v is None else v

    @property
    def ground_truth(self) -> dict[str, Any] | None:
        """``{"error_before", "error_after"}`` against the simulator's truth, when known."""
        if self.summary is not None:
            return {
                "error_before": dict(self.summary.error_before),
                "error_after": dict(self.summary.error_after),
            }
        if self.perturbed is not None:
            return {"error_before": dict(self.perturbed.error_before), "error_after": None}
        return None

    @property
    def simulated(self) -> bool:
        """A demo on the virtual clock (a demo served over the network runs on the wall clock)."""
        network = any(isinstance(r, NetworkRecord) for r in self.incidents)
        return self.demo is not None and self.demo.fast and not network


def load_run(run_dir: str | Path) -> RunData:
    """Read ``RUN_DIR/log.jsonl``; a missing directory, log or a log without records is a
    CablerefError.

    A line that is no record (a torn last line, an older or a foreign log's) is skipped and
    counted in ``unreadable``: a report of a damaged log shows what is there."""
    d = Path(run_dir)
    if not d.exists():
        raise InputError(f"RUN_DIR: {d} does not exist")
    if not d.is_dir():
        raise InputError(f"RUN_DIR: {d} is not a directory")
    log_path = d / LOG_NAME
    if not log_path.is_file():
        raise InputError(f"RUN_DIR: no {LOG_NAME} in {d} (not a run directory)")
    lines = list(iter_log(log_path))
    records = [r for r in lines if isinstance(r, Record)]
    if not records:
        bad = [x for x in lines if isinstance(x, Unreadable)]
        why = (
            f"{len(bad)} unreadable lines; line {bad[0].line}: {bad[0].reason}"
            if bad
            else "empty run log"
        )
        raise InputError(f"RUN_DIR: {log_path} has no records ({why})")
    run = RunData(
        run_dir=d, records=records, unreadable=[x for x in lines if isinstance(x, Unreadable)]
    )
    for r in records:
        # the events a run has at most one of: the last one wins
        if isinstance(r, DemoRecord):
            run.demo = r
        elif isinstance(r, TargetRecord):
            run.target = r
        elif isinstance(r, PerturbedRecord):
            run.perturbed = r
        elif isinstance(r, StartRecord):
            run.start = r
        elif isinstance(r, EndRecord):
            run.end = r
        elif isinstance(r, SummaryRecord):
            run.summary = r
        elif isinstance(r, MeasureRecord):
            run.measures.append(r)
        elif isinstance(r, CommandRecord):
            run.commands.append(r)
        elif isinstance(r, MovedRecord):
            run.moves.append(r)
        else:
            run.incidents.append(r)
    return run


def motion_phases(run: RunData) -> list[tuple[float, float]]:
    """Absolute (start, end) of each motion: from the moved records (or, failing those, from the
    command records)."""
    phases = [(m.t_move, m.t_move + m.duration_s) for m in run.moves]
    if not phases:
        phases = [(c.t, c.t + c.duration_s) for c in run.commands if c.t is not None]
    return phases


#: The phases of an iteration, in the order they happen (the keys of a row's ``time_s``).
TIME_PHASES: tuple[str, ...] = ("wait_s", "window_s", "compute_s", "move_s", "settle_s")


def _span(a: float | None, b: float | None) -> float | None:
    """``b - a`` in seconds when both are known, else None."""
    if a is None or b is None:
        return None
    return max(b - a, 0.0)


def _time_of(m: MeasureRecord, moved: MovedRecord | None) -> dict[str, float | None]:
    """Where one iteration's time went: waiting for fresh frames (settle by capture stamps or
    stillness), the measurement window, the computation up to the next move command (pose error,
    strategy, planning and checking the move), the move until the controller is idle again, and
    a fixed settle after it."""
    return {
        "wait_s": _span(m.t_called, m.t_start),
        "window_s": _span(m.t_start, m.t_end),
        "compute_s": _span(m.t_end, moved.t_move if moved else None),
        "move_s": _span(moved.t_move, moved.t_moved) if moved else None,
        "settle_s": _span(moved.t_moved, moved.settled_at) if moved else None,
    }


def time_totals(run: RunData, rows: list[dict[str, Any]]) -> dict[str, float | None]:
    """The run's time by phase (the sums of the rows' ``time_s``), the procedure's elapsed time
    and what no phase accounts for (start-up, the end, an R_og probe...)."""
    totals: dict[str, float | None] = {}
    for k in TIME_PHASES:
        vals = [r["time_s"][k] for r in rows if r["time_s"].get(k) is not None]
        totals[k] = float(sum(vals)) if vals else None
    totals["elapsed_s"] = run.end.elapsed_s if run.end is not None else None
    known = sum(v for k, v in totals.items() if k in TIME_PHASES and v is not None)
    totals["other_s"] = (
        max(totals["elapsed_s"] - known, 0.0) if totals["elapsed_s"] is not None else None
    )
    return totals


def iteration_rows(run: RunData) -> list[dict[str, Any]]:
    """The per-iteration table (the JSON of ``summary.json``): one row per measurement, with the
    motion that followed it."""
    t0 = run.t0
    cmd_by_it = {c.iteration: c for c in run.commands}
    # a moved record counts the moves done, i.e. the measurement's iteration + 1
    moved_by_it = {m.iteration: m for m in run.moves}
    rows = []
    for m in run.measures:
        it = m.iteration
        row: dict[str, Any] = {
            "iteration": it,
            "t_s": m.t_end - t0,
            "t_start": m.t_start,
            "t_end": m.t_end,
            "euler_et_deg": list(m.euler_et_deg),
            "dc_o_mm": list(m.dc_o_mm),
            "step": dict(m.step),
            "step_text": m.step_text,
            "n_frames": m.n_frames,
            "std_mm": list(m.std_mm),
            "std_deg": list(m.std_deg),
            "commanded": list(m.commanded),
        }
        cmd = cmd_by_it.get(it)
        moved = moved_by_it.get(it + 1)
        if moved is not None:
            row["move"] = {
                "duration_s": moved.duration_s,
                "t_move": moved.t_move,
                "t_moved": moved.t_moved,
                "settled_at": moved.settled_at,
            }
        elif cmd is not None:
            # commanded, but the log has no "moved" (a crash mid-move)
            row["move"] = {"duration_s": cmd.duration_s, "t_move": cmd.t}
        else:
            row["move"] = None
        row["time_s"] = _time_of(m, moved)
        rows.append(row)
    return rows


__all__ = [
    "LOG_NAME",
    "TIME_PHASES",
    "RunData",
    "describe_step",
    "iteration_rows",
    "load_run",
    "motion_phases",
    "time_totals",
]
