"""The run log: one JSON object per line, flushed (and synced) as it is written, so a crash loses
nothing that was logged.

The log's events are a contract between the writers (the procedure, the demo, the command line)
and the readers (the reports, re-rendered at any time from the log alone): :class:`Event` names
every event, :data:`REQUIRED_FIELDS` the fields each one must carry. :meth:`RunLog.write` refuses
an unknown event or a record without one of its required fields, so a typo fails where it is
written instead of leaving a hole in a report. A record may carry more fields than the required
ones (optional results, a ``to_dict()`` that grows); readers must not rely on those.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import Any

from cableref.base.clock import Clock
from cableref.base.errors import InputError
from cableref.base.jsonsafe import plain_json


class Event(StrEnum):
    """The events of a run log, in the order a demo writes them. A ``StrEnum``: a member equals
    its string, so records read back (plain strings) compare equal to the members."""

    # cableref.app.demo: the simulated cell and its ground truth
    DEMO = "demo"
    NETWORK = "network"  # the demo served over TCP/ADS and HTTP
    TARGET = "target"
    PERTURBED = "perturbed"
    # cableref.procedure.rog (through the demo or `cableref reference --estimate-rog`)
    ROG_ESTIMATE = "rog_estimate"
    # cableref.procedure.run: the look-and-move loop
    START = "start"
    MEASURE = "measure"
    COMMAND = "command"
    MOVED = "moved"
    DIVERGED = "diverged"
    RETURNED = "returned"
    RETURN_REFUSED = "return_refused"
    END = "end"
    # cableref.app.demo: the outcome against the ground truth
    SUMMARY = "summary"


#: The fields each event must carry (besides ``event`` and the clock's ``t``).
REQUIRED_FIELDS: Mapping[Event, frozenset[str]] = {
    Event.DEMO: frozenset({"scenario", "seed", "cell", "fast"}),
    # SimCellServer.info() and the ADS mode the client used
    Event.NETWORK: frozenset({"ads_mode", "ams_net_id", "camera_url", "ip_address", "tcp_port"}),
    Event.TARGET: frozenset({"name", "c_m", "true_pose"}),
    Event.PERTURBED: frozenset({"drift_mm", "drift_deg", "true_pose", "error_before"}),
    # RogEstimate.to_dict() (and, in a demo, the estimate's error against the truth)
    Event.ROG_ESTIMATE: frozenset({"R_og", "euler_deg", "spread_deg"}),
    Event.START: frozenset({"target", "commanded", "strategy", "params"}),
    Event.MEASURE: frozenset(
        {
            "iteration",
            "euler_et_deg",
            "dc_o_mm",
            "c_m",
            "euler_gp_deg",
            "std_mm",
            "std_deg",
            "n_frames",
            "t_called",
            "t_start",
            "t_end",
            "step",
            "commanded",
        }
    ),
    Event.COMMAND: frozenset({"iteration", "start", "end", "duration_s", "step"}),
    # iteration: the number of moves done, i.e. the measurement's iteration + 1
    # t_move: the move sent; t_moved: the controller idle again; settled_at: the settle's end
    Event.MOVED: frozenset({"iteration", "t_move", "t_moved", "duration_s", "settled_at"}),
    Event.DIVERGED: frozenset({"message"}),
    Event.RETURNED: frozenset({"pose"}),
    Event.RETURN_REFUSED: frozenset({"message"}),
    # ReferenceResult.to_dict(); halt: how the controller's halt went (base.domain.HaltResult)
    Event.END: frozenset(
        {
            "halt",
            "status",
            "converged",
            "iterations",
            "message",
            "start_pose",
            "final_commanded",
            "elapsed_s",
            "final_error",
        }
    ),
    Event.SUMMARY: frozenset(
        {
            "scenario",
            "strategy",
            "converged",
            "status",
            "iterations",
            "sim_time_s",
            "run_dir",
            "seed",
            "error_before",
            "error_after",
            "rog_error_deg",
            "message",
        }
    ),
}


def as_event(event: str) -> Event:
    """``event`` as an :class:`Event`; an InputError naming the known ones if it is none."""
    try:
        return Event(event)
    except ValueError:
        known = ", ".join(e.value for e in Event)
        raise InputError(f"run log: unknown event {event!r} (known: {known})") from None


def check_fields(event: str, fields: Mapping[str, Any]) -> Event:
    """Check that ``fields`` has every required field of ``event``; returns the Event."""
    ev = as_event(event)
    missing = REQUIRED_FIELDS[ev] - fields.keys()
    if missing:
        raise InputError(f"run log: event {ev.value!r} without {', '.join(sorted(missing))}")
    return ev


def check_record(rec: Mapping[str, Any]) -> Event:
    """Check one record as read back from a log (``{"event": ..., "t": ..., fields}``)."""
    if "event" not in rec:
        raise InputError(f"run log: a record without event: {dict(rec)!r}")
    return check_fields(
        str(rec["event"]), {k: v for k, v in rec.items() if k not in ("event", "t")}
    )


class RunLog:
    """Append-only JSONL; ``write(event, **fields)`` adds ``{"event": ..., "t": ..., ...}``."""

    def __init__(self, path: str | Path, clock: Clock | None = None, fsync: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("a", encoding="utf-8")
        self._clock = clock
        self._fsync = fsync
        self.records: list[dict[str, Any]] = []
        #: Called with every record once it is written (the live view reads the run this way);
        #: a listener must return at once and must not raise (it runs in the writer's thread).
        self.listeners: list[Callable[[dict[str, Any]], None]] = []

    def write(self, event: Event | str, **fields: Any) -> dict[str, Any]:
        """Append one record; an InputError (nothing written) for an unknown event or a missing
        required field (see :data:`REQUIRED_FIELDS`)."""
        ev = check_fields(event, fields)
        # the plain string, so that the records kept here equal those read back
        rec: dict[str, Any] = {"event": ev.value}
        if self._clock is not None:
            rec["t"] = float(self._clock.now())
        rec.update({k: plain_json(v) for k, v in fields.items()})
        self._f.write(json.dumps(rec, allow_nan=False) + "\n")
        self._f.flush()
        if self._fsync:
            os.fsync(self._f.fileno())
        self.records.append(rec)
        for listener in list(self.listeners):
            listener(rec)
        return rec

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """All records of a run log (a torn last line, from a crash mid-write, is skipped)."""
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


__all__ = [
    "REQUIRED_FIELDS",
    "Event",
    "RunLog",
    "as_event",
    "check_fields",
    "check_record",
    "read_log",
]
