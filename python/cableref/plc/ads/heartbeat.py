"""The two-way heartbeat: a thread writes the PC heartbeat (when the controller commands) and
watches the PLC's. What it finds is :attr:`Heartbeat.error`: a failed request (cleared by the
next success) or a PLC heartbeat that stood still (:class:`PlcWatchdogError`, cleared only when
it moves again)."""

from __future__ import annotations

import threading
import time

from cableref.plc.ads.errors import AdsPlcError, PlcWatchdogError
from cableref.plc.ads.link import AdsLink
from cableref.plc.interface import SYM_PC_HEARTBEAT, CableRefHeartbeat, CableRefStatus


class Heartbeat:
    """The heartbeat thread of one controller (``client_id``) on ``link``; ``write``: whether
    the PC heartbeat is written (a commanding controller) or only the PLC's is watched."""

    def __init__(self, link: AdsLink, client_id: int, *, write: bool) -> None:
        self._link = link
        self._client_id = client_id
        self._write = write
        self._period_s = link.settings.heartbeat_period_s
        self._watchdog_s = link.settings.plc_watchdog_s
        self._value = 0
        self._stop = threading.Event()
        self._paused = threading.Event()
        self._thread: threading.Thread | None = None
        #: What the thread found wrong, reported by the controller's next call.
        self.error: AdsPlcError | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def pause(self, paused: bool = True) -> None:
        """Stop (or resume) writing the PC heartbeat: for tests of the PLC's watchdog."""
        if paused:
            self._paused.set()
        else:
            self._paused.clear()

    def clear_error(self) -> None:
        self.error = None

    def _beat(self) -> CableRefStatus:
        """Write the PC heartbeat (unless paused or observing), then read the status."""
        if self._write and not self._paused.is_set():
            self._value = (self._value + 1) & 0xFFFFFFFF
            beat = CableRefHeartbeat(self._client_id, self._value)
            self._link.write("writing the PC heartbeat", SYM_PC_HEARTBEAT, beat)
        st = self._link.status()
        if self.error is not None and not isinstance(self.error, PlcWatchdogError):
            self.error = None
        return st

    def _loop(self) -> None:
        last_plc = -1
        last_change = time.monotonic()
        while not self._stop.wait(self._period_s):
            if self._link.fatal is not None or self._link.dead is not None:
                return
            try:
                st = self._beat()
            except AdsPlcError as exc:
                self.error = exc
                continue
            except Exception as exc:  # noqa: BLE001 - the heartbeat must outlive any failure
                self.error = AdsPlcError("PC heartbeat", f"{type(exc).__name__}: {exc}")
                continue
            now = time.monotonic()
            if st.heartbeat != last_plc:
                last_plc, last_change = st.heartbeat, now
                if isinstance(self.error, PlcWatchdogError):
                    self.error = None
            elif now - last_change > self._watchdog_s:
                self.error = PlcWatchdogError(
                    "PLC watchdog",
                    f"the PLC heartbeat stood still for {now - last_change:.2f} s",
                )
