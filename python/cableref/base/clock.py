"""Clocks: the real monotonic clock, and a virtual clock for ``--fast`` simulated runs.

Everything in the procedure that waits (settling, the measurement window, motions, frames) asks
its clock, so the same code runs in real time against hardware and in seconds in simulation.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Seconds on this clock (monotonic)."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` on this clock."""
        ...

    @property
    def virtual(self) -> bool: ...


class RealClock:
    """``time.monotonic`` and ``time.sleep``."""

    virtual = False

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class VirtualClock:
    """A clock that jumps: ``sleep`` advances it at once (thread-safe)."""

    virtual = True

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            with self._lock:
                self._t += float(seconds)


def sleep_until(clock: Clock, t: float) -> None:
    """Wait until ``clock.now() >= t``."""
    clock.sleep(t - clock.now())
