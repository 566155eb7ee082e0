"""A run read back from its ``log.jsonl``: the events sorted by kind (:class:`RunData`), the
per-iteration table and the motion phases, which the summary, the plot and the page share."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cableref.base.errors import InputError
from cableref.procedure.correction import Step
from cableref.procedure.log import Event, read_log

LOG_NAME = "log.jsonl"

_DEFAULT_THRESHOLD_MM = 0.1
_DEFAULT_THRESHOLD_DEG = 0.01


@dataclass
class RunData:
    """The events of one run, sorted by kind."""

    run_dir: Path
    records: list[dict[str, Any]]
    demo: dict[str, Any] | None = None
    target: dict[str, Any] | None = None
    perturbed: dict[str, Any] | None = None
    start: dict[str, Any] | None = None
    end: dict[str, Any] | None = None
    summary: dict[str, Any] | None = None
    measures: list[dict[str, Any]] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)
    moves: list[dict[str, Any]] = field(default_factory=list)
    incidents: list[dict[str, Any]] = field(default_factory=list)  # diverged, returned, ...

    @property
    def t0(self) -> float:
        """Time origin of the plot and tables: the start of the procedure."""
        if self.start is not None and "t" in self.start:
            return float(self.start["t"])
        if self.measures:
            return float(self.measures[0].get("t_start", self.measures[0].get("t", 0.0)))
        return 0.0

    @property
    def params(self) -> dict[str, Any]:
        p = self.start.get("params") if self.start is not None else None
        return dict(p) if isinstance(p, dict) else {}

    @property
    def threshold_mm(self) -> float:
        return float(self.params.get("threshold_position_mm", _DEFAULT_THRESHOLD_MM))

    @property
    def threshold_deg(self) -> float:
        return float(self.params.get("threshold_angle_deg", _DEFAULT_THRESHOLD_DEG))

    @property
    def ground_truth(self) -> dict[str, Any] | None:
        """``{"error_before", "error_after"}`` against the simulator's truth, when known."""
        if self.summary is not None and "error_before" in self.summary:
            return {
                "error_before": self.summary["error_before"],
                "error_after": self.summary.get("error_after"),
            }
        if self.perturbed is not None and "error_before" in self.perturbed:
            return {"error_before": self.perturbed["error_before"], "error_after": None}
        return None

    @property
    def simulated(self) -> bool:
        """A demo on the virtual clock (a demo served over the network runs on the wall clock)."""
        network = any(r["event"] == Event.NETWORK for r in self.incidents)
        return self.demo is not None and bool(self.demo.get("fast", False)) and not network


# The events a run has at most one of (the last one wins), by the RunData attribute they fill.
_SINGLE: dict[str, str] = {
    Event.DEMO: "demo",
    Event.TARGET: "target",
    Event.PERTURBED: "perturbed",
    Event.START: "start",
    Event.END: "end",
    Event.SUMMARY: "summary",
}


def load_run(run_dir: str | Path) -> RunData:
    """Read ``RUN_DIR/log.jsonl``; a missing directory, log or an empty log is a CablerefError.

    The records are not checked against the log's schema: a report of an older or a torn log
    shows what is there."""
    d = Path(run_dir)
    if not d.exists():
        raise InputError(f"RUN_DIR: {d} does not exist")
    if not d.is_dir():
        raise InputError(f"RUN_DIR: {d} is not a directory")
    log_path = d / LOG_NAME
    if not log_path.is_file():
        raise InputError(f"RUN_DIR: no {LOG_NAME} in {d} (not a run directory)")
    records = [r for r in read_log(log_path) if isinstance(r, dict) and "event" in r]
    if not records:
        raise InputError(f"RUN_DIR: {log_path} has no records (empty run log)")
    run = RunData(run_dir=d, records=records)
    for r in records:
        ev = r["event"]
        if ev in _SINGLE:
            setattr(run, _SINGLE[ev], r)
        elif ev == Event.MEASURE:
            run.measures.append(r)
        elif ev == Event.COMMAND:
            run.commands.append(r)
        elif ev == Event.MOVED:
            run.moves.append(r)
        else:
            run.incidents.append(r)
    return run


def _vec(r: Mapping[str, Any], key: str) -> list[float]:
    v = r.get(key)
    if not isinstance(v, list | tuple) or len(v) != 3:
        return [math.nan] * 3
    return [float(x) for x in v]


def motion_phases(run: RunData) -> list[tuple[float, float]]:
    """Absolute (start, end) of each motion: from the moved events (or, failing those, from the
    command events)."""
    phases = []
    for m in run.moves:
        if "t_move" in m and "duration_s" in m:
            t = float(m["t_move"])
            phases.append((t, t + float(m["duration_s"])))
    if not phases:
        for c in run.commands:
            if "t" in c and "duration_s" in c:
                t = float(c["t"])
                phases.append((t, t + float(c["duration_s"])))
    return phases


def describe_step(step: Mapping[str, Any] | None) -> str:
    """One line for a logged step (:meth:`Step.to_dict`), in the words of :meth:`Step.describe`.

    A step the procedure does not know (an older log, another program's) is listed field by
    field rather than misdescribed."""
    if not step:
        return ""
    try:
        return Step.from_dict(dict(step)).describe()
    except (InputError, KeyError, TypeError, ValueError, IndexError):
        pass
    extras = []
    for k, v in step.items():
        if k == "kind":
            continue
        if isinstance(v, float):
            extras.append(f"{k} {v:+.4g}")
        elif isinstance(v, list) and all(isinstance(x, int | float) for x in v):
            extras.append(f"{k} [" + ", ".join(f"{float(x):+.4g}" for x in v) + "]")
        elif isinstance(v, int | str):
            extras.append(f"{k} {v}")
    kind = str(step.get("kind", "?"))
    return kind + (" (" + ", ".join(extras) + ")" if extras else "")


#: The phases of an iteration, in the order they happen (the keys of a row's ``time_s``).
TIME_PHASES: tuple[str, ...] = ("wait_s", "window_s", "compute_s", "move_s", "settle_s")


def _span(a: Any, b: Any) -> float | None:
    """``b - a`` in seconds when both are logged numbers, else None (an older or torn log)."""
    if isinstance(a, int | float) and isinstance(b, int | float):
        return max(float(b) - float(a), 0.0)
    return None


def _time_of(m: Mapping[str, Any], moved: Mapping[str, Any] | None) -> dict[str, float | None]:
    """Where one iteration's time went: waiting for fresh frames (settle by capture stamps or
    stillness), the measurement window, the computation up to the next move command (pose error,
    strategy, planning and checking the move), the move until the controller is idle again, and
    a fixed settle after it."""
    t_move = moved.get("t_move") if moved else None
    return {
        "wait_s": _span(m.get("t_called"), m.get("t_start")),
        "window_s": _span(m.get("t_start"), m.get("t_end")),
        "compute_s": _span(m.get("t_end"), t_move),
        "move_s": _span(t_move, moved.get("t_moved")) if moved else None,
        "settle_s": _span(moved.get("t_moved"), moved.get("settled_at")) if moved else None,
    }


def time_totals(run: RunData, rows: list[dict[str, Any]]) -> dict[str, float | None]:
    """The run's time by phase (the sums of the rows' ``time_s``), the procedure's elapsed time
    and what no phase accounts for (start-up, the end, an R_og probe...)."""
    totals: dict[str, float | None] = {}
    for k in TIME_PHASES:
        vals = [r["time_s"][k] for r in rows if r["time_s"].get(k) is not None]
        totals[k] = float(sum(vals)) if vals else None
    elapsed = (run.end or {}).get("elapsed_s")
    totals["elapsed_s"] = float(elapsed) if isinstance(elapsed, int | float) else None
    known = sum(v for k, v in totals.items() if k in TIME_PHASES and v is not None)
    totals["other_s"] = (
        max(totals["elapsed_s"] - known, 0.0) if totals["elapsed_s"] is not None else None
    )
    return totals


def iteration_rows(run: RunData) -> list[dict[str, Any]]:
    """The per-iteration table: one row per measurement, with the motion that followed it."""
    t0 = run.t0
    cmd_by_it = {c.get("iteration"): c for c in run.commands}
    moved_by_it = {m.get("iteration"): m for m in run.moves}
    rows = []
    for m in run.measures:
        it = m.get("iteration")
        t_end = float(m.get("t_end", m.get("t", t0)))
        row: dict[str, Any] = {
            "iteration": it,
            "t_s": t_end - t0,
            "t_start": m.get("t_start"),
            "t_end": m.get("t_end"),
            "euler_et_deg": _vec(m, "euler_et_deg"),
            "dc_o_mm": _vec(m, "dc_o_mm"),
            "step": m.get("step"),
            "step_text": describe_step(m.get("step")),
            "n_frames": m.get("n_frames"),
            "std_mm": m.get("std_mm"),
            "std_deg": m.get("std_deg"),
            "commanded": m.get("commanded"),
        }
        cmd = cmd_by_it.get(it)
        # run.py logs "moved" with the count of moves done, i.e. iteration + 1.
        moved = moved_by_it.get(it + 1) if isinstance(it, int) else None
        if moved is not None:
            row["move"] = {
                "duration_s": moved.get("duration_s"),
                "t_move": moved.get("t_move"),
                "t_moved": moved.get("t_moved"),
                "settled_at": moved.get("settled_at"),
            }
        elif cmd is not None:  # commanded, but the log has no "moved" (a crash mid-move)
            row["move"] = {"duration_s": cmd.get("duration_s"), "t_move": cmd.get("t")}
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
