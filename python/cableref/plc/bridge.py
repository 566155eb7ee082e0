"""The ADS bridge to the TwinCAT PLC: :class:`AdsController` implements the procedure's
``Controller`` protocol over pyads.

Every structure goes in one request (the command mailbox with head = tail = sequence number),
the status is polled by handle, a sum read fetches status and mailbox together when the link is
(re)established, a heartbeat thread writes the PC heartbeat and watches the PLC's. Commands are
acknowledged through ``status.seq_ack``: a command is written again only while the PLC has not
acknowledged its sequence number, and the PLC latches each sequence number once, so a reconnect
never sends a move twice nor loses one; a changed ``boot_id`` (the PLC restarted) ends the move
with a :class:`PlcError` instead.

One PLC obeys one client: every command carries the controller's ``client_id`` (random per
controller) and name, the controller claims the PLC when it connects (CLAIM) and releases it when
it closes (RELEASE), and the PLC refuses every command of another client while the owner's
heartbeat lives. A controller that finds the PLC claimed by another live client is refused before
it writes anything, naming the owner; a reconnect keeps the claim (the PLC frees it only after
``OWNER_TIMEOUT_MS`` of silence, longer than the reconnect window).

Modes: ``"pose"`` sends MOVE_POSE (target pose and duration; the PLC interpolates and runs its
IK, as the IPAnema 3 CNC does); ``"cables"`` samples the septic trajectory at 1 ms (Rust core)
and streams the set-points in chunks of one request each, paced by the PLC's ring read index.
"""

from __future__ import annotations

import ctypes
import math
import os
import random
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, TypeVar

import numpy as np
import pyads
from pyads import ADSError
from pyads import constants as ads_const
from pyads.structs import SAdsSumRequest, SAdsSymbolEntry

from cableref.base.arrays import F64
from cableref.base.domain import HaltResult
from cableref.base.errors import InputError, PlcError
from cableref.plc.adslib_output import CAPTURE
from cableref.plc.interface import (
    ADSERR_CLIENT_SYNCTIMEOUT,
    ADSERR_DEVICE_SYMBOLNOTFOUND,
    CLIENT_NAME_BYTES,
    CYCLE_S,
    INTERFACE_VERSION,
    MAX_CABLES,
    OWNER_TIMEOUT_MS,
    PLC_REPORTED,
    RING_SAMPLES,
    SYM_COMMAND,
    SYM_INTERFACE_VERSION,
    SYM_PC_HEARTBEAT,
    SYM_STATUS,
    CableRefCommand,
    CableRefHeartbeat,
    CableRefStatus,
    Command,
    PlcErrorId,
    State,
    client_name,
    samples_per_chunk,
)
from cableref.robot import Robot
from cableref.robot.trajectory import Trajectory

T = TypeVar("T")

#: AdsLib keeps one TCP connection per route and the pyads test server handles one request per
#: read of its socket: every ADS request of this process goes through this lock, one at a time.
ADS_LOCK = threading.RLock()

_LINK_ERRORS = (ADSError, RuntimeError, OSError)


class AdsPlcError(PlcError):
    """A :class:`PlcError` with what was being done, the ADS error code and the PLC error id.

    ``ads_code`` is the ADS return code (``-1`` when the failure was reported by the PLC logic or
    found by the bridge, e.g. a timeout of the handshake); ``plc_error_id`` is a
    :class:`~cableref.plc.interface.PlcErrorId` or 0.
    """

    def __init__(
        self, action: str, detail: str, ads_code: int = PLC_REPORTED, plc_error_id: int = 0
    ) -> None:
        self.action = action
        self.ads_code = ads_code
        self.plc_error_id = plc_error_id
        code = f"ADS error {ads_code}" if ads_code != PLC_REPORTED else "reported by the PLC"
        if plc_error_id:
            code += f", PLC error {_error_name(plc_error_id)}"
        super().__init__(f"{action}: {detail} ({code})")


class PlcWatchdogError(AdsPlcError):
    """The PLC's heartbeat stood still: the PLC (or its task) is not running. Cleared only when
    the heartbeat moves again, not by the next successful read."""


def _error_name(error_id: int) -> str:
    try:
        return f"{PlcErrorId(error_id).name} ({error_id})"
    except ValueError:
        return f"unknown ({error_id})"


def default_client_name() -> str:
    """``host pid N``: who holds a PLC, as another client's refusal names it."""
    suffix = f" pid {os.getpid()}"
    host = socket.gethostname().encode("ascii", "replace").decode("ascii") or "?"
    return host[: max(CLIENT_NAME_BYTES - len(suffix), 1)] + suffix


def owner_text(st: CableRefStatus) -> str:
    """The owner a status names: ``'host pid 4711' (client id 0x1a2b3c4d, heard 12 ms ago)``."""
    name = client_name(st.owner_name) or "unnamed"
    return f"{name!r} (client id {st.owner_id:#010x}, heard {st.owner_age} ms ago)"


def _ads_code(exc: BaseException) -> int:
    code = getattr(exc, "err_code", None)
    return int(code) if isinstance(code, int) else PLC_REPORTED


class _Overtaken(Exception):
    """The PLC acknowledged our sequence number for another client's command."""

    def __init__(self, st: CableRefStatus) -> None:
        super().__init__("overtaken")
        self.st = st


#: How often a command is sent again under a new number after another client's refused command
#: took its number (each time the PLC changed nothing).
_OVERTAKEN_RETRIES = 3


@dataclass
class _Move:
    seq: int
    trajectory: Trajectory
    mode: str
    total: int


class AdsController:
    """The TwinCAT PLC over ADS, as a procedure ``Controller``.

    ``robot``: the nominal robot (must match the PLC's cable count). ``ams_net_id`` /
    ``ams_port``: the PLC runtime's AMS address (851 = first PLC runtime); ``ip_address``: its IP
    (default: the first four parts of the net id). ``mode``: ``"pose"`` or ``"cables"``.
    ``timeout_s``: bound of every handshake wait and of the first connection; ``ads_timeout_s``:
    AdsLib's per-request timeout; ``heartbeat_period_s``: PC heartbeat period (the PLC halts after
    ``HEARTBEAT_TIMEOUT_MS`` of silence); ``plc_watchdog_s``: the bridge reports a PLC whose
    heartbeat stands still this long; ``reconnect_window_s``: how long the reconnect recipe tries
    before giving up, counted from the first failure of an outage (shared by the heartbeat thread
    and the caller: a dead PLC is reported once this window has passed, and every later request
    fails at once with the same error); ``pose_tolerance``: how far (m, rad) a trajectory's
    start may be from the commanded pose; ``local_ams_net_id``: on Linux, the AMS net id of this PC
    (``pyads.set_local_address``; it must match the route entered on the PLC, see
    ``plc/README.md``). ``claim``: take the PLC's claim at ``open()`` (the default: the controller
    commands); ``False`` opens an observer that reads the status and sends nothing (``cableref plc
    status``). ``client_name``: how other clients' refusals name this one (default ``host pid N``,
    ASCII, at most 32 bytes).

    While it is open, AdsLib's own output on file descriptor 2 is captured and logged at debug
    level (:mod:`cableref.plc.adslib_output`): an ADS failure reaches the user as the one
    :class:`AdsPlcError` the bridge raises.
    """

    def __init__(
        self,
        robot: Robot,
        ams_net_id: str = "127.0.0.1.1.1",
        ams_port: int = 851,
        ip_address: str | None = None,
        *,
        mode: str = "pose",
        timeout_s: float = 2.0,
        ads_timeout_s: float = 0.5,
        heartbeat_period_s: float = 0.05,
        plc_watchdog_s: float = 1.0,
        reconnect_window_s: float = 3.0,
        pose_tolerance: float = 1e-6,
        local_ams_net_id: str | None = None,
        claim: bool = True,
        client_name: str | None = None,
    ) -> None:
        if mode not in ("pose", "cables"):
            raise InputError(f"mode: expected 'pose' or 'cables', got {mode!r}")
        if robot.n_cables > MAX_CABLES:
            raise InputError(
                f"robot: {robot.n_cables} cables, the PLC interface carries at most {MAX_CABLES}"
            )
        for name, v in (
            ("timeout_s", timeout_s),
            ("ads_timeout_s", ads_timeout_s),
            ("heartbeat_period_s", heartbeat_period_s),
        ):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name}: must be > 0, got {v}")
        name = default_client_name() if client_name is None else str(client_name)
        raw_name = name.encode("ascii", "replace")
        if not raw_name or len(raw_name) > CLIENT_NAME_BYTES:
            raise InputError(
                f"client_name: 1 to {CLIENT_NAME_BYTES} ASCII characters, got {client_name!r}"
            )
        self._robot = robot
        self.mode = mode
        #: This controller on the PLC: every command and heartbeat carries it (never 0).
        self.client_id = random.randrange(1, 2**32)
        self.client_name = name
        self._client_name_raw = raw_name
        self.claim = bool(claim)
        # the PLC acknowledged our CLAIM and we have not released it
        self._owner = False
        self.ams_net_id = ams_net_id
        self.ams_port = int(ams_port)
        self.ip_address = ip_address or ".".join(ams_net_id.split(".")[:4])
        self.timeout_s = float(timeout_s)
        self.ads_timeout_s = float(ads_timeout_s)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.plc_watchdog_s = float(plc_watchdog_s)
        self.reconnect_window_s = float(reconnect_window_s)
        self.pose_tolerance = float(pose_tolerance)
        self.reconnects = 0
        self._m = robot.n_cables
        self._chunk = samples_per_chunk(self._m)
        self._conn: pyads.Connection | None = None
        self._handles: dict[str, int] = {}
        self._sum_request: Any = None
        self._generation = 0
        self._boot_id: int | None = None
        self._fatal: AdsPlcError | None = None
        self._link_error: AdsPlcError | None = None
        self._stream_error: BaseException | None = None
        self._cmd_lock = threading.Lock()
        self._cmd = CableRefCommand()
        self._cmd_values = np.ctypeslib.as_array(self._cmd.setpoints)
        self._move: _Move | None = None
        self._pose_override: F64 | None = None
        self._streamer: threading.Thread | None = None
        self._halt_requested = threading.Event()
        self._hb_stop = threading.Event()
        self._hb_paused = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self._hb_value = 0
        self._last_status: CableRefStatus | None = None
        # the outage in progress: when its first request failed, and once the reconnect window
        # has passed, the error every request raises from then on
        self._lost_at: float | None = None
        self._dead: tuple[str, int] | None = None
        # a move was sent and not yet seen to end: halt() has something to stop
        self._moving = False
        self._captured = False
        CAPTURE.acquire()
        self._captured = True
        try:
            if local_ams_net_id is not None:
                pyads.set_local_address(local_ams_net_id)
            self.open()
        except BaseException:
            self._release_capture()
            raise

    # --- protocol properties
    @property
    def robot(self) -> Robot:
        return self._robot

    @property
    def address(self) -> str:
        return f"{self.ip_address} (AMS {self.ams_net_id}:{self.ams_port})"

    def __repr__(self) -> str:
        return f"AdsController({self.address}, mode={self.mode!r})"

    # --- connection ----------------------------------------------------------------------------
    def open(self) -> None:
        """Connect, acquire handles, read the status (one attempt bounded by ``timeout_s``)."""
        if self._conn is not None:
            return
        deadline = time.monotonic() + self.timeout_s
        last: BaseException | None = None
        with ADS_LOCK:
            while True:
                try:
                    st = self._establish()
                    break
                except _LINK_ERRORS as exc:
                    last = exc
                    self._drop()
                except BaseException:
                    self._drop()  # refused (version, sizes): close the connection now
                    raise
                if time.monotonic() + 0.05 > deadline:
                    raise AdsPlcError(
                        f"connecting to the PLC at {self.address}",
                        f"unreachable within {self.timeout_s:g} s ({last})",
                        _ads_code(last),
                    ) from last
                time.sleep(0.05)
        if st.n_cables != self._m:
            self.close()
            raise AdsPlcError(
                f"connecting to the PLC at {self.address}",
                f"the PLC drives {st.n_cables} cables, the robot has {self._m}",
            )
        self._boot_id = st.boot_id
        self._last_status = st
        if self.claim:
            try:
                self._take_claim(st)
            except BaseException:
                self.close()
                raise
        self._hb_stop.clear()
        self._hb_thread = threading.Thread(target=self._heartbeat_loop, daemon=True)
        self._hb_thread.start()

    def _refusal(self, action: str, st: CableRefStatus) -> AdsPlcError:
        return AdsPlcError(
            action,
            f"the PLC is driven by another client, {owner_text(st)}; this one is refused until "
            "that client closes, or its heartbeat has been silent for the PLC's "
            f"OWNER_TIMEOUT_MS ({OWNER_TIMEOUT_MS / 1000:g} s)",
            plc_error_id=PlcErrorId.NOT_OWNER,
        )

    def _take_claim(self, st: CableRefStatus) -> None:
        """CLAIM, unless the status already names another live owner (then nothing is
        written: the owner's mailbox is never overwritten)."""

        def fill(c: CableRefCommand) -> None:
            c.command = Command.CLAIM

        self._send(fill, f"connecting to the PLC at {self.address}", st)
        self._owner = True

    def close(self) -> None:
        """Release the claim (RELEASE: the PLC halts a running move), stop the heartbeat and
        disconnect. Without a link the release is skipped: the PLC halts a move after its
        heartbeat timeout and frees the claim after ``OWNER_TIMEOUT_MS``."""
        self._halt_requested.set()
        if self._streamer is not None:
            self._streamer.join(timeout=self.timeout_s)
        if self._owner:
            self._owner = False
            if self._fatal is None and self._dead is None and self._conn is not None:

                def fill(c: CableRefCommand) -> None:
                    c.command = Command.RELEASE

                try:
                    self._send(fill, "releasing the PLC")
                except AdsPlcError:
                    pass  # the PLC frees the claim itself once the heartbeat is silent
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
            self._hb_thread = None
        with ADS_LOCK:
            if self._conn is not None and self._dead is None:
                for h in self._handles.values():
                    try:
                        self._conn.release_handle(h)
                    except _LINK_ERRORS:
                        pass
            self._drop()
        self._release_capture()

    def _release_capture(self) -> None:
        if self._captured:
            self._captured = False
            CAPTURE.release()

    def __enter__(self) -> AdsController:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _drop(self) -> None:
        if self._conn is not None:
            try:
                self._conn.close()
            except _LINK_ERRORS:
                pass
        self._conn = None
        self._handles = {}

    def _establish(self) -> CableRefStatus:
        """Open the connection, get handles and symbol info, return the status (sum read)."""
        conn = pyads.Connection(self.ams_net_id, self.ams_port, self.ip_address)
        conn.open()
        self._conn = conn
        conn.set_timeout(max(int(self.ads_timeout_s * 1000), 1))
        handles = {}
        sums = (SAdsSumRequest * 2)()
        self._check_version(conn)
        for name in (SYM_COMMAND, SYM_STATUS, SYM_PC_HEARTBEAT):
            handles[name] = int(conn.get_handle(name))
        for i, name in enumerate((SYM_STATUS, SYM_COMMAND)):
            info = conn.read_write(
                ads_const.ADSIGRP_SYM_INFOBYNAMEEX,
                0,
                SAdsSymbolEntry,
                name,
                pyads.PLCTYPE_STRING,
            )
            sums[i].iGroup, sums[i].iOffset, sums[i].size = info.iGroup, info.iOffs, info.size
        want = (ctypes.sizeof(CableRefStatus), ctypes.sizeof(CableRefCommand))
        if (sums[0].size, sums[1].size) != want:
            raise AdsPlcError(
                f"connecting to the PLC at {self.address}",
                f"symbol sizes {sums[0].size}, {sums[1].size} bytes differ from the interface's "
                f"{want[0]}, {want[1]}: PLC and PC run different interface versions",
            )
        self._handles = handles
        self._sum_request = sums
        self._generation += 1
        st, _ = self._snapshot_raw(conn)
        return st

    def _check_version(self, conn: pyads.Connection) -> None:
        # Before the sizes: two layouts of the same size would pass a size check.
        action = f"connecting to the PLC at {self.address}"
        try:
            version = int(conn.read_by_name(SYM_INTERFACE_VERSION, pyads.PLCTYPE_UDINT))
        except ADSError as exc:
            if _ads_code(exc) != ADSERR_DEVICE_SYMBOLNOTFOUND:
                raise  # a link failure: retried by the caller
            raise AdsPlcError(
                action,
                f"the PLC has no {SYM_INTERFACE_VERSION} (an interface older than version 2); "
                f"this cableref speaks interface version {INTERFACE_VERSION}",
                _ads_code(exc),
            ) from exc
        if version != INTERFACE_VERSION:
            raise AdsPlcError(
                action,
                f"the PLC runs interface version {version}, this cableref speaks version "
                f"{INTERFACE_VERSION}: load the PLC project of this cableref release (plc/)",
            )

    def _snapshot_raw(self, conn: pyads.Connection) -> tuple[CableRefStatus, CableRefCommand]:
        raw = conn.read_write(
            ads_const.ADSIGRP_SUMUP_READ, 2, None, self._sum_request, None, check_length=False
        )
        data = bytes(raw)
        codes = np.frombuffer(data[:8], dtype="<u4")
        if codes.any():
            raise ADSError(int(codes.max()))
        n_st = ctypes.sizeof(CableRefStatus)
        st = CableRefStatus.from_buffer_copy(data, 8)
        cmd = CableRefCommand.from_buffer_copy(data, 8 + n_st)
        return st, cmd

    def _dead_error(self, action: str) -> AdsPlcError:
        assert self._dead is not None
        detail, code = self._dead
        return AdsPlcError(action, detail, code)

    def _reconnect(self, action: str, cause: BaseException) -> None:
        """The recipe: close, open, re-acquire handles; fail for good if the PLC restarted.

        The window is counted from the outage's first failure, whichever thread met it: the
        heartbeat thread and the caller do not take a window each (that reported a dead PLC
        after twice the window), and once it has passed the link is dead for this controller."""
        if self._dead is not None:
            raise self._dead_error(action) from cause
        if self._lost_at is None:
            self._lost_at = time.monotonic()
        deadline = self._lost_at + self.reconnect_window_s
        last: BaseException = cause
        while True:
            self._drop()
            try:
                st = self._establish()
                break
            except _LINK_ERRORS as exc:
                last = exc
            if time.monotonic() + 0.05 > deadline:
                self._drop()
                self._dead = (
                    f"link to the PLC at {self.address} lost and not back within "
                    f"{self.reconnect_window_s:g} s ({last})",
                    _ads_code(last),
                )
                raise self._dead_error(action) from last
            time.sleep(0.05)
        self._lost_at = None
        self.reconnects += 1
        if st.boot_id != self._boot_id:
            self._fatal = AdsPlcError(
                action,
                f"the PLC at {self.address} restarted (boot id {self._boot_id} -> {st.boot_id}): "
                "its motion state is lost and the move is not sent again; reconnect with a new "
                "AdsController",
            )
            raise self._fatal
        if self._owner and st.owner_id not in (0, self.client_id):
            self._owner = False
            self._fatal = AdsPlcError(
                action,
                f"while the link was down the PLC at {self.address} was claimed by another "
                f"client, {owner_text(st)}: nothing more is sent",
                plc_error_id=PlcErrorId.NOT_OWNER,
            )
            raise self._fatal

    def _io(self, action: str, fn: Callable[[pyads.Connection], T]) -> T:
        """One ADS request, with the reconnect recipe and one retry on a link failure."""
        if self._fatal is not None:
            raise self._fatal
        if self._dead is not None:
            raise self._dead_error(action)
        with ADS_LOCK:
            gen = self._generation
            try:
                if self._conn is None:
                    raise ADSError(ADSERR_CLIENT_SYNCTIMEOUT, "not connected")
                return fn(self._conn)
            except _LINK_ERRORS as exc:
                if self._generation == gen or self._conn is None:
                    self._reconnect(action, exc)
                elif self._dead is not None:
                    raise self._dead_error(action) from exc
            assert self._conn is not None
            try:
                return fn(self._conn)
            except _LINK_ERRORS as exc:
                raise AdsPlcError(action, f"{exc}", _ads_code(exc)) from exc

    # --- low-level access
    def status(self) -> CableRefStatus:
        """Read the PLC status (one request by handle)."""
        st = self._io(
            "reading the PLC status",
            lambda c: c.read(
                ads_const.ADSIGRP_SYM_VALBYHND,
                self._handles[SYM_STATUS],
                CableRefStatus,
                return_ctypes=True,
            ),
        )
        assert isinstance(st, CableRefStatus)
        self._check_boot(st, "reading the PLC status")
        self._last_status = st
        return st

    def snapshot(self) -> tuple[CableRefStatus, CableRefCommand]:
        """Status and command mailbox in one sum read."""
        st, cmd = self._io("reading status and mailbox", self._snapshot_raw)
        self._check_boot(st, "reading status and mailbox")
        return st, cmd

    def write_mailbox_bytes(self, data: bytes) -> None:
        """Write raw bytes at the start of the mailbox (diagnostics: a torn write is a prefix)."""
        buf = (ctypes.c_ubyte * len(data)).from_buffer_copy(data)
        self._io(
            "writing the mailbox",
            lambda c: c.write(
                ads_const.ADSIGRP_SYM_VALBYHND, self._handles[SYM_COMMAND], buf, type(buf)
            ),
        )

    def _check_boot(self, st: CableRefStatus, action: str) -> None:
        if self._boot_id is not None and st.boot_id != self._boot_id:
            self._fatal = AdsPlcError(
                action, f"the PLC at {self.address} restarted (boot id changed); move state lost"
            )
            raise self._fatal

    def _raise_link_errors(self) -> None:
        if self._fatal is not None:
            raise self._fatal
        if self._link_error is not None:
            raise self._link_error

    # --- the handshake
    def _send(
        self,
        fill: Callable[[CableRefCommand], None],
        action: str,
        prev: CableRefStatus | None = None,
    ) -> CableRefStatus:
        """Write one command (head = tail = seq_ack + 1) in one request and wait for its ack.

        ``prev``: a status read after the previous command's acknowledgement (saves a read).
        """
        if not self.claim:
            raise AdsPlcError(
                action, "this AdsController only observes the PLC (claim=False): it sends nothing"
            )
        with self._cmd_lock:
            if prev is None:
                prev = self.status()
            for _ in range(_OVERTAKEN_RETRIES + 1):
                if prev.owner_id not in (0, self.client_id):
                    # another live client holds the PLC: writing the mailbox could overwrite
                    # its command before the PLC latched it; the PLC would refuse ours anyway
                    raise self._refusal(action, prev)
                seq = (prev.seq_ack + 1) & 0xFFFFFFFF or 1
                cmd = self._cmd
                ctypes.memset(ctypes.addressof(cmd), 0, ctypes.sizeof(cmd))
                fill(cmd)
                cmd.n_cables = self._m
                cmd.client_id = self.client_id
                cmd.client_name[: len(self._client_name_raw)] = list(self._client_name_raw)
                cmd.head = cmd.tail = seq
                known = (prev.error_id, prev.error_seq) if prev.state == State.ERROR else None
                try:
                    return self._write_and_ack(cmd, seq, action, known)
                except _Overtaken as o:
                    st = o.st
                    if st.owner_id not in (0, self.client_id):
                        raise self._refusal(action, st) from None
                    if st.ack_result != PlcErrorId.NOT_OWNER:
                        raise AdsPlcError(
                            action,
                            f"the PLC latched command seq {seq} of another client (id "
                            f"{st.ack_client:#010x}) instead of ours",
                            plc_error_id=st.ack_result,
                        ) from None
                    # a command of another client took our number and was refused: the PLC
                    # changed nothing and never latched ours; send it again, numbered anew
                    prev = st
            raise AdsPlcError(
                action,
                f"another client's refused commands took our sequence number "
                f"{_OVERTAKEN_RETRIES + 1} times in a row (last client id {prev.ack_client:#010x})",
                plc_error_id=PlcErrorId.NOT_OWNER,
            )

    def _write_and_ack(
        self,
        cmd: CableRefCommand,
        seq: int,
        action: str,
        known_error: tuple[int, int] | None = None,
    ) -> CableRefStatus:
        """Write, then poll the status until ``seq_ack == seq``; ``known_error``: an error the
        PLC reported before this write (a torn earlier write with the same number)."""
        self._io(
            action,
            lambda c: c.write(
                ads_const.ADSIGRP_SYM_VALBYHND, self._handles[SYM_COMMAND], cmd, CableRefCommand
            ),
        )
        deadline = time.monotonic() + self.timeout_s
        while True:
            st = self.status()
            if st.seq_ack == seq:
                if st.ack_client != self.client_id:
                    raise _Overtaken(st)
                if st.ack_result == PlcErrorId.NOT_OWNER:
                    raise self._refusal(action, st)
                if st.state == State.ERROR and st.error_seq == seq:
                    raise AdsPlcError(
                        action, f"the PLC rejected command seq {seq}", plc_error_id=st.error_id
                    )
                return st
            if (
                st.state == State.ERROR
                and st.error_seq == seq
                and (st.error_id, st.error_seq) != known_error
            ):
                raise AdsPlcError(
                    action, f"command seq {seq} not latched", plc_error_id=st.error_id
                )
            if time.monotonic() > deadline:
                raise AdsPlcError(
                    action,
                    f"command seq {seq} not acknowledged within {self.timeout_s:g} s "
                    f"(PLC acknowledged seq {st.seq_ack}, PLC heartbeat {st.heartbeat})",
                    ADSERR_CLIENT_SYNCTIMEOUT,
                )
            time.sleep(0.0002)

    # --- Controller protocol -------------------------------------------------------------------
    def commanded_pose(self) -> F64:
        """The PLC's commanded pose ``[x, y, z, a, b, c]``; after a halted ``cables`` move, the
        trajectory's pose at the last set-point the PLC consumed."""
        st = self.status()
        if st.pose_valid:
            self._pose_override = None
            return np.array(st.pose[:], dtype=np.float64)
        if self._pose_override is None and self._move is not None and st.move_seq == self._move.seq:
            k = max(min(st.ring_read, self._move.total) - 1, 0)
            self._pose_override = self._move.trajectory.at(k * CYCLE_S).pose
        if self._pose_override is None:
            raise AdsPlcError("reading the commanded pose", "the PLC does not know its pose")
        return self._pose_override.copy()

    def is_idle(self) -> bool:
        if self._streamer is not None and self._streamer.is_alive():
            return False
        idle = bool(self.status().state != State.BUSY)
        if idle:
            self._moving = False
        return idle

    def move_along(self, trajectory: Trajectory) -> None:
        """Check ``trajectory`` and start it; returns once the PLC has accepted the move."""
        action = "starting a move"
        if not isinstance(trajectory, Trajectory):
            raise InputError(f"trajectory: expected Trajectory, got {type(trajectory).__name__}")
        if trajectory.robot.n_cables != self._m:
            raise InputError(
                f"trajectory: {trajectory.robot.n_cables} cables, the controller has {self._m}"
            )
        if self.mode == "pose" and trajectory.space != "operational":
            raise InputError(
                "trajectory: mode 'pose' runs operational-space moves (the PLC interpolates the "
                f"pose); got space {trajectory.space!r}: use mode='cables'"
            )
        self._raise_link_errors()
        self._raise_stream_error()
        if not self.is_idle():
            raise AdsPlcError(action, "a move is still running: wait_idle() or halt() first")
        st = self.status()
        if st.state == State.ERROR:
            raise AdsPlcError(
                action,
                "the PLC is in ERROR: send RESET first (`cableref plc reset`, or reset())",
                plc_error_id=st.error_id,
            )
        start = np.asarray(trajectory.start, dtype=np.float64)
        pose = self.commanded_pose()
        gap = float(np.max(np.abs(start - pose)))
        if gap > self.pose_tolerance:
            raise InputError(
                f"trajectory: starts {gap:.3g} away from the commanded pose "
                f"{np.round(pose, 6).tolist()}: plan it from commanded_pose()"
            )
        trajectory.check(CYCLE_S)  # TrajectoryError before anything is sent
        self._halt_requested.clear()
        self._stream_error = None
        # from the first write on, the PLC may be moving (a Ctrl-C while waiting for the
        # acknowledgement leaves a move that the PLC latches afterwards)
        self._moving = True
        if self.mode == "pose":
            end = [float(v) for v in trajectory.end]

            def fill(c: CableRefCommand) -> None:
                c.command = Command.MOVE_POSE
                c.target_pose[:] = end
                c.duration = float(trajectory.duration)

            st = self._send(fill, "sending MOVE_POSE")
            self._move = _Move(st.seq_ack, trajectory, "pose", st.total_count)
            self._pose_override = None
            return
        lengths = np.ascontiguousarray(trajectory.sample(CYCLE_S).lengths)
        total = lengths.shape[0]
        st = self._send_chunk(lengths, 0, trajectory)
        self._move = _Move(st.seq_ack, trajectory, "cables", total)
        self._pose_override = None
        if st.ring_write < total:
            self._streamer = threading.Thread(
                target=self._stream, args=(lengths, trajectory, st), daemon=True
            )
            self._streamer.start()

    def _send_chunk(
        self, lengths: F64, start: int, traj: Trajectory, prev: CableRefStatus | None = None
    ) -> CableRefStatus:
        total = lengths.shape[0]
        n = min(self._chunk, total - start)
        end = [float(v) for v in traj.end]

        def fill(c: CableRefCommand) -> None:
            c.command = Command.MOVE_CABLES
            c.target_pose[:] = end
            c.duration = float(traj.duration)
            c.total_count = total
            c.chunk_start = start
            c.chunk_count = n
            self._cmd_values[: n * self._m] = lengths[start : start + n].ravel()

        st = self._send(fill, f"streaming set-points {start}..{start + n - 1} of {total}", prev)
        if st.ring_write != start + n:
            raise AdsPlcError(
                "streaming set-points",
                f"the PLC holds {st.ring_write} set-points of the move, "
                f"the bridge sent {start + n}",
            )
        return st

    def _stream(self, lengths: F64, traj: Trajectory, st: CableRefStatus) -> None:
        total = lengths.shape[0]
        sent = st.ring_write
        seq0 = st.move_seq
        try:
            while sent < total and not self._halt_requested.is_set():
                if st.move_seq != seq0 or st.state != State.BUSY:
                    if st.state == State.ERROR:
                        raise AdsPlcError(
                            "streaming set-points",
                            f"the PLC stopped the move after {st.ring_read} of {total}",
                            plc_error_id=st.error_id,
                        )
                    raise AdsPlcError(
                        "streaming set-points",
                        f"the move ended on the PLC after {st.ring_read} of {total} set-points",
                    )
                n = min(self._chunk, total - sent)
                space = RING_SAMPLES - (st.ring_write - st.ring_read)
                if space < n:
                    time.sleep(max((n - space) * CYCLE_S * 0.5, 0.0005))
                    st = self.status()
                    continue
                st = self._send_chunk(lengths, sent, traj, st)
                sent = st.ring_write
        except BaseException as exc:  # noqa: BLE001 - reported by wait_idle / the next call
            self._stream_error = exc

    def _raise_stream_error(self) -> None:
        err, self._stream_error = self._stream_error, None
        if err is not None:
            raise err

    def wait_idle(self, timeout_s: float) -> None:
        """Block until the move has ended; ``PlcError`` on timeout, PLC error or link loss."""
        deadline = time.monotonic() + float(timeout_s)
        if self._streamer is not None:
            self._streamer.join(timeout=max(deadline - time.monotonic(), 0.0))
            if self._streamer.is_alive():
                raise AdsPlcError("waiting for the move", f"still streaming after {timeout_s:g} s")
            self._streamer = None
        self._raise_stream_error()
        while True:
            self._raise_link_errors()
            st = self.status()
            if st.state == State.ERROR:
                raise AdsPlcError(
                    "waiting for the move",
                    f"the PLC stopped at set-point {st.ring_read} of {st.total_count}",
                    plc_error_id=st.error_id,
                )
            if st.state != State.BUSY:
                self._moving = False
                return
            if time.monotonic() > deadline:
                raise AdsPlcError(
                    "waiting for the move",
                    f"still running after {timeout_s:g} s (set-point {st.ring_read} of "
                    f"{st.total_count})",
                    ADSERR_CLIENT_SYNCTIMEOUT,
                )
            time.sleep(0.002)

    def halt(self) -> HaltResult:
        """Stop streaming and send HALT (the PLC holds the last set-point).

        ``"acknowledged"`` once the PLC latched the HALT; ``"not_needed"`` when no move was
        running (nothing is sent); ``"timed_out"`` when the HALT could not be delivered (the
        link is gone, for good or for longer than the handshake's ``timeout_s``): the PLC then
        stops by itself when the PC heartbeat stops. Never raises for a link failure: the halt
        is part of every stop path, the failure that caused it is what gets reported."""
        self._halt_requested.set()
        if self._streamer is not None:
            self._streamer.join(timeout=self.timeout_s)
            self._streamer = None
        self._stream_error = None
        if not self._moving:
            return "not_needed"
        if self._fatal is not None or self._dead is not None:
            return "timed_out"

        def fill(c: CableRefCommand) -> None:
            c.command = Command.HALT

        try:
            self._send(fill, "sending HALT")
        except AdsPlcError:
            return "timed_out"
        self._moving = False
        return "acknowledged"

    def reset(self) -> None:
        """Acknowledge a PLC error (RESET): ERROR -> IDLE."""

        def fill(c: CableRefCommand) -> None:
            c.command = Command.RESET

        self._link_error = None
        self._send(fill, "sending RESET")

    # --- heartbeat ----------------------------------------------------------------------------
    def pause_heartbeat(self, paused: bool = True) -> None:
        """Stop (or resume) writing the PC heartbeat: for tests of the PLC's watchdog."""
        if paused:
            self._hb_paused.set()
        else:
            self._hb_paused.clear()

    def _write_heartbeat(self, conn: pyads.Connection) -> None:
        beat = CableRefHeartbeat(self.client_id, self._hb_value)
        conn.write(
            ads_const.ADSIGRP_SYM_VALBYHND,
            self._handles[SYM_PC_HEARTBEAT],
            beat,
            CableRefHeartbeat,
        )

    def _heartbeat_loop(self) -> None:
        last_plc = -1
        last_change = time.monotonic()
        while not self._hb_stop.wait(self.heartbeat_period_s):
            if self._fatal is not None or self._dead is not None:
                return
            try:
                if self.claim and not self._hb_paused.is_set():
                    self._hb_value = (self._hb_value + 1) & 0xFFFFFFFF
                    self._io("writing the PC heartbeat", self._write_heartbeat)
                st = self.status()
                if self._link_error is not None and not isinstance(
                    self._link_error, PlcWatchdogError
                ):
                    self._link_error = None
            except AdsPlcError as exc:
                self._link_error = exc
                continue
            except Exception as exc:  # noqa: BLE001 - the heartbeat must outlive any failure
                self._link_error = AdsPlcError("PC heartbeat", f"{type(exc).__name__}: {exc}")
                continue
            now = time.monotonic()
            if st.heartbeat != last_plc:
                last_plc, last_change = st.heartbeat, now
                if isinstance(self._link_error, PlcWatchdogError):
                    self._link_error = None
            elif now - last_change > self.plc_watchdog_s:
                self._link_error = PlcWatchdogError(
                    "PLC watchdog",
                    f"the PLC heartbeat stood still for {now - last_change:.2f} s",
                )


__all__ = [
    "ADS_LOCK",
    "AdsController",
    "AdsPlcError",
    "PlcWatchdogError",
    "default_client_name",
    "owner_text",
]
