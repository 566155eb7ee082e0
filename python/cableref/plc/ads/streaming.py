"""Streaming cable set-points (mode ``"cables"``): the septic trajectory sampled at 1 ms, sent
in chunks of one request each (MOVE_CABLES), paced by the PLC's ring read index. The first
chunk is sent by the caller; a thread sends the rest, and what went wrong in it is reported by
the controller's next call (:meth:`SetpointStream.raise_error`)."""

from __future__ import annotations

import threading
import time

from cableref.base.arrays import F64
from cableref.plc.ads.commands import CommandChannel
from cableref.plc.ads.errors import AdsPlcError
from cableref.plc.ads.link import AdsLink
from cableref.plc.interface import (
    CYCLE_S,
    RING_SAMPLES,
    CableRefCommand,
    CableRefStatus,
    Command,
    State,
    samples_per_chunk,
)
from cableref.robot.trajectory import Trajectory


class SetpointStream:
    """The set-point streaming of one controller: :meth:`send_chunk`, the thread (:meth:`start`)
    and its stop (``halt_requested``)."""

    def __init__(self, link: AdsLink, commands: CommandChannel, n_cables: int) -> None:
        self._link = link
        self._commands = commands
        self._m = n_cables
        self._chunk = samples_per_chunk(n_cables)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        #: Set by halt() and close(): the thread sends nothing more.
        self.halt_requested = threading.Event()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def begin(self) -> None:
        """A new move: forget the last one's halt request and error."""
        self.halt_requested.clear()
        self._error = None

    def send_chunk(
        self, lengths: F64, start: int, traj: Trajectory, prev: CableRefStatus | None = None
    ) -> CableRefStatus:
        """MOVE_CABLES with the set-points from ``start`` on (as many as one chunk holds)."""
        total = lengths.shape[0]
        n = min(self._chunk, total - start)
        end = [float(v) for v in traj.end]
        values = self._commands.setpoints

        def fill(c: CableRefCommand) -> None:
            c.command = Command.MOVE_CABLES
            c.target_pose[:] = end
            c.duration = float(traj.duration)
            c.total_count = total
            c.chunk_start = start
            c.chunk_count = n
            values[: n * self._m] = lengths[start : start + n].ravel()

        action = f"streaming set-points {start}..{start + n - 1} of {total}"
        st = self._commands.send(fill, action, prev)
        if st.ring_write != start + n:
            raise AdsPlcError(
                "streaming set-points",
                f"the PLC holds {st.ring_write} set-points of the move, "
                f"the bridge sent {start + n}",
            )
        return st

    def start(self, lengths: F64, traj: Trajectory, st: CableRefStatus) -> None:
        """Send the rest of ``lengths`` in a thread (``st``: the first chunk's status)."""
        self._thread = threading.Thread(target=self._run, args=(lengths, traj, st), daemon=True)
        self._thread.start()

    def join(self, timeout_s: float) -> bool:
        """Wait for the thread; whether it has ended (then it is forgotten)."""
        if self._thread is None:
            return True
        self._thread.join(timeout=max(timeout_s, 0.0))
        if self._thread.is_alive():
            return False
        self._thread = None
        return True

    def stop(self, timeout_s: float) -> None:
        """Ask the thread to send nothing more, wait for it and drop its error."""
        self.halt_requested.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None
        self._error = None

    def raise_error(self) -> None:
        """Raise (once) what went wrong in the thread."""
        err, self._error = self._error, None
        if err is not None:
            raise err

    def _run(self, lengths: F64, traj: Trajectory, st: CableRefStatus) -> None:
        total = lengths.shape[0]
        sent = st.ring_write
        seq0 = st.move_seq
        try:
            while sent < total and not self.halt_requested.is_set():
                if st.move_seq != seq0 or st.state != State.BUSY:
                    raise _ended(st, total)
                n = min(self._chunk, total - sent)
                space = RING_SAMPLES - (st.ring_write - st.ring_read)
                if space < n:
                    time.sleep(max((n - space) * CYCLE_S * 0.5, 0.0005))
                    st = self._link.status()
                    continue
                st = self.send_chunk(lengths, sent, traj, st)
                sent = st.ring_write
        except BaseException as exc:  # noqa: BLE001 - reported by wait_idle / the next call
            self._error = exc


def _ended(st: CableRefStatus, total: int) -> AdsPlcError:
    """The error of a move that ended on the PLC before every set-point was sent."""
    if st.state == State.ERROR:
        return AdsPlcError(
            "streaming set-points",
            f"the PLC stopped the move after {st.ring_read} of {total}",
            plc_error_id=st.error_id,
        )
    return AdsPlcError(
        "streaming set-points",
        f"the move ended on the PLC after {st.ring_read} of {total} set-points",
    )
