"""A stop request from outside the loop (the live view's HALT button, another thread).

:class:`StopRequest` is thread-safe: any thread calls :meth:`StopRequest.request`; the loop of
:func:`cableref.procedure.run.run_reference` checks it before every step and during its waits,
halts the controller and ends the run with status ``halted``. Whoever requests the stop should
also call the controller's ``halt()`` itself at once: the loop notices the request between its
steps and before every frame of a measurement (the window ends at the next frame), not in the
middle of a move (the controller is already halted by then).
"""

from __future__ import annotations

import threading

from cableref.base.clock import Clock
from cableref.base.domain import HaltResult


class StopRequest:
    """A one-way latch with a reason: once requested, it stays requested."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self._lock = threading.Lock()
        self._reason = ""
        self._halt: HaltResult | None = None

    def request(self, reason: str = "stop requested") -> bool:
        """Ask the loop to stop; True for the first request (later ones keep the first reason)."""
        with self._lock:
            if self._event.is_set():
                return False
            self._reason = str(reason) or "stop requested"
            self._event.set()
            return True

    def record_halt(self, result: HaltResult) -> None:
        """How the requester's own halt of the controller went: the run's end record says it
        (the loop's later halt finds the platform stopped already, ``not_needed``). A halt that
        stopped something (``acknowledged``, ``timed_out``) is kept over ``not_needed``."""
        with self._lock:
            if self._halt is None or self._halt == "not_needed":
                self._halt = result

    @property
    def halt(self) -> HaltResult | None:
        """The requester's halt result, None when it recorded none."""
        with self._lock:
            return self._halt

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    @property
    def reason(self) -> str:
        with self._lock:
            return self._reason

    def sleep(self, clock: Clock, seconds: float, step_s: float = 0.05) -> bool:
        """Wait ``seconds`` on ``clock`` in steps of ``step_s``, returning early (True) once a stop
        is requested; False when the whole wait passed."""
        if seconds <= 0:
            return self.requested
        end = clock.now() + seconds
        while not self.requested:
            left = end - clock.now()
            if left <= 0:
                return False
            clock.sleep(min(step_s, left))
        return True


__all__ = ["StopRequest"]
