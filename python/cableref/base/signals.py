"""Stop signals: Ctrl-C (SIGINT) and SIGTERM as one exception, and a shield for the stop path.

The command line installs :func:`stop_signals` once: both signals then raise :class:`Interrupted`
in the main thread wherever it is (a sleep, a wait for the PLC, a measurement window), so that
the one stop path of a run (halt the controller, write the end record and the report) runs for
both. :class:`Interrupted` is a ``BaseException`` but not a ``KeyboardInterrupt``: click turns a
KeyboardInterrupt into "Aborted!" and exit code 1, while the command line must exit 128 + the
signal number (130, 143) after the stop path has run.

:func:`deferred_signals` shields the stop path itself: a second Ctrl-C while the controller
halts or the report is written is noted, not raised, so it cannot skip the halt.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """The process got a stop signal (``signum``); the command line exits ``128 + signum``."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(f"stopped by {signal.Signals(self.signum).name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def _raise_interrupted(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signum)


def stop_signals() -> None:
    """Make SIGINT and SIGTERM raise :class:`Interrupted` in the main thread. A SIGINT that is
    ignored (a job started in the background by a shell) stays ignored, as the shell asked."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _raise_interrupted)
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        signal.signal(signal.SIGTERM, _raise_interrupted)


#: Signals noted while a shield was up (for tests and the log), oldest first.
deferred: list[int] = []
_depth = 0


@contextmanager
def deferred_signals() -> Iterator[None]:
    """While the block runs, a SIGINT or SIGTERM is noted in :data:`deferred` instead of
    raising: the block (a halt, an end record, a report) runs to its end. Re-entrant; outside
    the main thread it does nothing (signals are delivered to the main thread only)."""
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved: dict[int, Any] = {}
    if _depth == 0:
        for signum in STOP_SIGNALS:
            current = signal.getsignal(signum)
            if current not in (signal.SIG_IGN, None):
                saved[signum] = current
                signal.signal(signum, _note)
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        for restored, handler in saved.items():
            signal.signal(restored, handler)


def _note(signum: int, frame: FrameType | None) -> None:
    deferred.append(signum)


__all__ = ["STOP_SIGNALS", "Interrupted", "deferred", "deferred_signals", "stop_signals"]
