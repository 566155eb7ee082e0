"""The run log: one JSON object per line, flushed (and synced) as it is written, so a crash loses
nothing that was logged.

The log's events are a contract between the writers (the procedure, the demo, the command line)
and the readers (the reports, the live view, the command line's progress, re-rendered at any time
from the log alone): each event is one frozen, typed record class of
:mod:`cableref.procedure.records`. :meth:`RunLog.write` takes a record (or an event and its
fields, made into that event's record and so checked the same way), so a typo or a wrong type
fails where it is written instead of leaving a hole in a report; its listeners and
:attr:`RunLog.records` see the typed records, and :func:`~cableref.procedure.records.read_records`
reads a log back into them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from cableref.base.clock import Clock
from cableref.base.errors import InputError, StorageError
from cableref.base.jsonsafe import plain_json
from cableref.procedure.records import RECORD_TYPES, Event, Record, read_log_lines, read_records


def as_event(event: str) -> Event:
    """``event`` as an :class:`Event`; an InputError naming the known ones if it is none."""
    try:
        return Event(event)
    except ValueError:
        known = ", ".join(e.value for e in Event)
        raise InputError(f"run log: unknown event {event!r} (known: {known})") from None


def make_record(event: Event | str, **fields: Any) -> Record:
    """The record of ``event`` with ``fields`` (JSON-able values or numpy arrays); an InputError
    naming the event and the field for an unknown event, a missing or a mistyped field."""
    ev = as_event(event)
    return RECORD_TYPES[ev].from_json({k: plain_json(v) for k, v in fields.items()})


class RunLog:
    """Append-only JSONL of typed records (``{"event": ..., "t": ..., ...}`` per line)."""

    def __init__(self, path: str | Path, clock: Clock | None = None, fsync: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("a", encoding="utf-8")
        self._clock = clock
        self._fsync = fsync
        self.records: list[Record] = []
        #: Where the log goes on after a write to ``path`` failed (a full disk): None until then.
        self.moved_to: Path | None = None
        #: Called with every record once it is written (the live view reads the run this way);
        #: a listener must return at once and must not raise (it runs in the writer's thread).
        self.listeners: list[Callable[[Record], None]] = []

    def write(self, record: Record | Event | str, **fields: Any) -> Record:
        """Append one record, stamped with the clock's time; an event and its fields are made
        into its record first (:func:`make_record`: an InputError, nothing written, for an
        unknown event or a missing or mistyped field). Returns the record as written."""
        if isinstance(record, Record):
            if fields:
                raise InputError("run log: a record is written without further fields")
            rec = record
        else:
            rec = make_record(record, **fields)
        if self._clock is not None:
            rec = dataclasses.replace(rec, t=float(self._clock.now()))
        line = json.dumps(rec.to_json(), allow_nan=False) + "\n"
        try:
            self._append(line)
        except OSError as exc:
            self._move_on(exc, line)
            self.records.append(rec)
            raise StorageError(
                f"{self.path}: the run log cannot be written ({exc.strerror or exc}); the run "
                f"stops, its log goes on in {self.moved_to}"
            ) from None
        self.records.append(rec)
        for listener in list(self.listeners):
            listener(rec)
        return rec

    def _append(self, line: str) -> None:
        self._f.write(line)
        self._f.flush()
        if self._fsync:
            os.fsync(self._f.fileno())

    def _move_on(self, exc: OSError, line: str) -> None:
        """A write failed (a full disk, a lost mount): the log goes on in a file of the
        temporary folder, holding every record so far and ``line``, so that nothing logged is
        lost and the end record can still be written. A second failure there is final."""
        if self.moved_to is not None:
            raise StorageError(
                f"{self.moved_to}: the run log cannot be written there either "
                f"({exc.strerror or exc})"
            ) from exc
        with contextlib.suppress(OSError):
            self._f.close()  # what it buffered is lost with the disk; the records are here
        folder = Path(tempfile.mkdtemp(prefix="cableref-run-"))
        self.moved_to = folder / self.path.name
        self._f = self.moved_to.open("a", encoding="utf-8")
        for r in self.records:
            self._f.write(json.dumps(r.to_json(), allow_nan=False) + "\n")
        self._append(line)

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
    """All records of a run log as JSON objects (a torn last line, from a crash mid-write, is
    skipped); :func:`~cableref.procedure.records.read_records` reads them typed."""
    out = []
    for line in read_log_lines(path):
        if not isinstance(line, str):
            continue
        try:
            out.append(json.loads(line))
        except (json.JSONDecodeError, RecursionError):
            continue
    return out


__all__ = [
    "Event",
    "RunLog",
    "as_event",
    "make_record",
    "read_log",
    "read_records",
]
