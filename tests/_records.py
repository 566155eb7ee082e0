"""The tests read a run's log as the package's typed records (``procedure.records``), the same
classes the reports, the live view and the CLI's progress read; no test parses a log line by key."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

from cableref.procedure.records import Record, read_records

R = TypeVar("R", bound=Record)


def records(path: Path, kind: type[R]) -> list[R]:
    """The records of one class in the log at ``path`` (a run directory or its ``log.jsonl``)."""
    log = path / "log.jsonl" if path.is_dir() else path
    return [r for r in read_records(log) if isinstance(r, kind)]


def events(path: Path) -> list[str]:
    """The event of every record in the log, in order."""
    log = path / "log.jsonl" if path.is_dir() else path
    return [r.event.value for r in read_records(log)]
