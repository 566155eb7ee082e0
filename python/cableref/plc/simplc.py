"""The simulated PLC: the ADS symbols of ``plc/twincat`` on a pyads test server, and the logic of
``FB_CableRefBridge`` in a 1 ms consumer thread that drives a pluggable :class:`Plant`.

The server is ``pyads.testserver.AdsTestServer`` with an ``AdvancedHandler`` whose variables are
created up front (the command mailbox, the status, the PC heartbeat). Two changes make it behave
like PLC memory: a write shorter than a variable overwrites only its first bytes (so a torn
write leaves ``head != tail`` as on a real PLC), and a failing request (unknown symbol, oversize
write) is answered with its ADS error code instead of killing the server's connection thread.

The consumer runs cycles of ``cycle_s`` (1 ms) in virtual time: it sleeps, then runs every cycle
that is due in one batch (at ``speed`` times real time; a batch is capped, the excess is dropped
and counted in :attr:`SimulatedPlc.dropped_cycles`). The heartbeat watchdog uses wall-clock time.
"""

from __future__ import annotations

import collections
import ctypes
import math
import random
import socket
import struct
import threading
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike
from pyads import constants as ads_const
from pyads.testserver import AdsTestServer, AdvancedHandler
from pyads.testserver.advanced_handler import PLCVariable
from pyads.testserver.handler import AmsPacket, AmsResponseData

from cableref.base.arrays import F64, pose6
from cableref.base.errors import CablerefError, InputError, PlcError, TrajectoryError
from cableref.plc.interface import (
    ADSERR_DEVICE_INVALIDSIZE,
    ADSERR_DEVICE_SYMBOLNOTFOUND,
    CHUNK_VALUES,
    CYCLE_S,
    HEARTBEAT_TIMEOUT_MS,
    INTERFACE_VERSION,
    MAX_CABLES,
    PLC_REPORTED,
    PREFILL_SAMPLES,
    RING_SAMPLES,
    SYM_COMMAND,
    SYM_INTERFACE_VERSION,
    SYM_PC_HEARTBEAT,
    SYM_STATUS,
    TORN_TIMEOUT_MS,
    CableRefCommand,
    CableRefStatus,
    Command,
    PlcErrorId,
    State,
)
from cableref.robot import Robot
from cableref.robot.trajectory import Trajectory

DEFAULT_PORT = 48898
_ADSERR_DEVICE_ERROR = 0x700


@runtime_checkable
class Plant(Protocol):
    """What the simulated PLC drives: the cable drives (and whatever hangs on them)."""

    def command_lengths(self, lengths: F64) -> None:
        """Take the cable length set-points ``(m,)`` of one consumed 1 ms cycle (a copy)."""
        ...

    def actual_lengths(self) -> F64:
        """The measured cable lengths ``(m,)`` (the drives' encoders)."""
        ...


class RecordingPlant:
    """A perfect plant: actual = last commanded; keeps a count and, optionally, every set-point."""

    def __init__(self, initial_lengths: ArrayLike, *, keep_history: bool = False) -> None:
        self.last: F64 = np.array(initial_lengths, dtype=np.float64)
        self.count = 0
        self.keep_history = keep_history
        self.history: list[F64] = []
        self._lock = threading.Lock()

    def command_lengths(self, lengths: F64) -> None:
        with self._lock:
            self.last = lengths
            self.count += 1
            if self.keep_history:
                self.history.append(lengths)

    def actual_lengths(self) -> F64:
        with self._lock:
            return self.last.copy()

    def take_history(self) -> F64:
        """Every recorded set-point ``(n, m)`` since the last call, and clear the record."""
        with self._lock:
            h, self.history = self.history, []
        m = self.last.shape[0]
        return np.array(h, dtype=np.float64).reshape(-1, m)


# --- the ADS server side ----------------------------------------------------------------------
class _AdsFault(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


class _MemoryVariable(PLCVariable):
    """A PLC variable with memory semantics: short writes overwrite a prefix; no notifications."""

    def write(self, value: bytes, request: AmsPacket | None = None) -> None:
        old: bytes = self.__dict__["value"]
        if len(value) > len(old):
            raise _AdsFault(ADSERR_DEVICE_INVALIDSIZE)
        self.value = value if len(value) == len(old) else value + old[len(value) :]


class _Handler(AdvancedHandler):
    """AdvancedHandler that answers failures with an ADS error code."""

    def handle_request(self, request: AmsPacket) -> AmsResponseData:
        try:
            return super().handle_request(request)
        except _AdsFault as exc:
            code = exc.code
        except KeyError:
            code = ADSERR_DEVICE_SYMBOLNOTFOUND
        except Exception:  # noqa: BLE001 - a test server must answer, whatever went wrong
            code = _ADSERR_DEVICE_ERROR
        state = struct.unpack("<H", request.ams_header.state_flags)[0] | 0x0001
        return AmsResponseData(
            struct.pack("<H", state), request.ams_header.error_code, struct.pack("<I", code)
        )


def _make_variable(name: str, size: int, symbol_type: str) -> _MemoryVariable:
    return _MemoryVariable(name, bytes(size), ads_const.ADST_VOID, symbol_type)


# --- the PLC logic (FB_CableRefBridge) ----------------------------------------------------------
@dataclass(frozen=True)
class LatchedCommand:
    """One command the simulated PLC latched (for tests and diagnostics)."""

    seq: int
    command: int
    chunk_start: int
    chunk_count: int
    error_id: int


class _Logic:
    """The function block's state, stepped one cycle at a time (not thread-safe by itself)."""

    def __init__(self, robot: Robot, plant: Plant, pose: F64, boot_id: int) -> None:
        self.robot = robot
        self.plant = plant
        self.m = robot.n_cables
        self.limits = robot.length_limits.copy()
        self.ring = np.zeros((RING_SAMPLES, self.m))
        self.st = CableRefStatus()
        self.st.boot_id = boot_id
        self.st.n_cables = self.m
        self.st.state = State.IDLE
        self.st.pose_valid = 1
        self.st.pose[:] = [float(v) for v in pose]
        lengths = robot.ik(pose)
        self.st.lengths_cmd[: self.m] = [float(v) for v in lengths]
        self.pose_samples: F64 | None = None
        self.pose_lengths: F64 | None = None
        self.cable_target: F64 = pose.copy()
        self.started = False
        self.cycles = 0
        self.torn_since: int | None = None
        self.torn_reported: int | None = None
        self.latched: list[LatchedCommand] = []
        self.moves_started: list[tuple[int, int]] = []  # (seq, command)

    # -- helpers
    def _fail(self, error: PlcErrorId, seq: int) -> None:
        self._stop_motion()
        self.st.state = State.ERROR
        self.st.error_id = error
        self.st.error_seq = seq

    def _stop_motion(self) -> None:
        if self.st.state != State.BUSY:
            return
        if self.st.active_command == Command.MOVE_POSE and self.pose_samples is not None:
            k = max(self.st.ring_read - 1, 0)
            self.st.pose[:] = [float(v) for v in self.pose_samples[k]]
        elif self.st.active_command == Command.MOVE_CABLES and self.st.ring_read > 0:
            self.st.pose_valid = 0  # stopped somewhere along streamed lengths: pose unknown
        self.pose_samples = None
        self.started = False
        self.st.state = State.IDLE

    def halt(self) -> None:
        self._stop_motion()

    def heartbeat_lost(self) -> None:
        if self.st.state == State.BUSY:
            self._fail(PlcErrorId.HEARTBEAT_LOST, self.st.move_seq)

    # -- the mailbox
    def check_mailbox(self, raw: bytes) -> None:
        head = struct.unpack_from("<I", raw, 0)[0]
        tail = struct.unpack_from("<I", raw, len(raw) - 4)[0]
        if head != tail:
            if self.torn_since is None:
                self.torn_since = self.cycles
            elif self.cycles - self.torn_since >= TORN_TIMEOUT_MS and self.torn_reported != head:
                self.torn_reported = head
                self._fail(PlcErrorId.TORN_COMMAND, head)
            return
        self.torn_since = None
        if head == self.st.seq_ack:
            return
        cmd = CableRefCommand.from_buffer_copy(raw)
        err = self._latch(cmd)
        self.st.seq_ack = head
        self.latched.append(
            LatchedCommand(head, cmd.command, cmd.chunk_start, cmd.chunk_count, int(err))
        )
        if err != PlcErrorId.NONE:
            self._fail(err, head)

    def _latch(self, cmd: CableRefCommand) -> PlcErrorId:
        st = self.st
        seq = cmd.head
        if seq != (st.seq_ack + 1) & 0xFFFFFFFF:
            return PlcErrorId.BAD_SEQUENCE
        if cmd.command == Command.RESET:
            if st.state == State.ERROR:
                st.state = State.IDLE
                st.error_id = PlcErrorId.NONE
                st.error_seq = 0
            return PlcErrorId.NONE
        if cmd.command == Command.HALT:
            self._stop_motion()
            return PlcErrorId.NONE
        if cmd.command not in (Command.MOVE_POSE, Command.MOVE_CABLES):
            return PlcErrorId.BAD_COMMAND
        if cmd.n_cables != self.m:
            return PlcErrorId.BAD_CABLE_COUNT
        if st.state == State.ERROR:
            return PlcErrorId.NOT_READY
        if cmd.command == Command.MOVE_POSE:
            return self._latch_pose(cmd)
        return self._latch_chunk(cmd)

    def _latch_pose(self, cmd: CableRefCommand) -> PlcErrorId:
        st = self.st
        if st.state == State.BUSY:
            return PlcErrorId.BUSY
        if not st.pose_valid:
            return PlcErrorId.NOT_READY
        target = np.array(cmd.target_pose[:], dtype=np.float64)
        if not (math.isfinite(cmd.duration) and cmd.duration > 0) or not np.all(
            np.isfinite(target)
        ):
            return PlcErrorId.BAD_POSE
        try:
            start = np.array(st.pose[:], dtype=np.float64)
            samples = Trajectory(self.robot, start, target, duration=cmd.duration).sample(CYCLE_S)
        except TrajectoryError:
            return PlcErrorId.LIMITS
        except CablerefError:
            return PlcErrorId.BAD_POSE
        self.pose_samples = samples.poses
        self.cable_target = target
        self._begin(cmd, len(samples.t))
        self.pose_lengths = samples.lengths
        st.ring_write = st.total_count
        return PlcErrorId.NONE

    def _begin(self, cmd: CableRefCommand, total: int) -> None:
        st = self.st
        st.state = State.BUSY
        st.active_command = cmd.command
        st.move_seq = cmd.head
        st.total_count = total
        st.ring_read = 0
        st.ring_write = 0
        st.move_time = 0.0
        self.started = False
        self.moves_started.append((cmd.head, cmd.command))

    def _latch_chunk(self, cmd: CableRefCommand) -> PlcErrorId:
        st = self.st
        k = cmd.chunk_count
        if k < 1 or k * self.m > CHUNK_VALUES:
            return PlcErrorId.BAD_COMMAND
        if cmd.chunk_start == 0:
            if st.state == State.BUSY:
                return PlcErrorId.BUSY
            if cmd.total_count < k:
                return PlcErrorId.BAD_COMMAND
        elif not (st.state == State.BUSY and st.active_command == Command.MOVE_CABLES):
            return PlcErrorId.CHUNK_GAP
        elif cmd.chunk_start != st.ring_write:
            return PlcErrorId.CHUNK_GAP
        elif cmd.chunk_start + k > st.total_count:
            return PlcErrorId.BAD_COMMAND
        elif st.ring_write + k - st.ring_read > RING_SAMPLES:
            return PlcErrorId.RING_OVERFLOW
        values = np.ctypeslib.as_array(cmd.setpoints)[: k * self.m].reshape(k, self.m)
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        if not (np.all(np.isfinite(values)) and np.all(values >= lo) and np.all(values <= hi)):
            return PlcErrorId.LIMITS
        if cmd.chunk_start == 0:
            self._begin(cmd, cmd.total_count)
            self.cable_target = np.array(cmd.target_pose[:], dtype=np.float64)
        rows = (st.ring_write + np.arange(k)) % RING_SAMPLES
        self.ring[rows] = values
        st.ring_write += k
        return PlcErrorId.NONE

    # -- motion, one cycle
    def step_motion(self) -> None:
        st = self.st
        if st.state != State.BUSY:
            return
        if st.active_command == Command.MOVE_POSE:
            i = st.ring_read
            assert self.pose_samples is not None and self.pose_lengths is not None
            lengths = self.pose_lengths[i].copy()
            st.pose[:] = [float(v) for v in self.pose_samples[i]]
        else:
            if not self.started:
                if st.ring_write < min(st.total_count, PREFILL_SAMPLES):
                    return
                self.started = True
                st.pose_valid = 0
            if st.ring_read >= st.ring_write:
                self._fail(PlcErrorId.UNDERRUN, st.move_seq)
                return
            lengths = self.ring[st.ring_read % RING_SAMPLES].copy()
        self.plant.command_lengths(lengths)
        st.lengths_cmd[: self.m] = lengths.tolist()
        st.ring_read += 1
        st.move_time = st.ring_read * CYCLE_S
        if st.ring_read >= st.total_count:
            if st.active_command == Command.MOVE_CABLES:
                st.pose[:] = [float(v) for v in self.cable_target]
                st.pose_valid = 1
            self.pose_samples = None
            st.state = State.DONE


class SimulatedPlc:
    """A simulated TwinCAT PLC on the pyads test server, driving ``plant``.

    ``with SimulatedPlc(robot, plant) as plc: AdsController(robot, **plc.address)``.
    """

    def __init__(
        self,
        robot: Robot,
        plant: Plant | None = None,
        *,
        port: int = DEFAULT_PORT,
        ip_address: str = "127.0.0.1",
        ams_net_id: str = "127.0.0.1.1.1",
        ams_port: int = 851,
        initial_pose: ArrayLike | None = None,
        speed: float = 1.0,
        heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_MS / 1000.0,
        max_batch: int = 200,
        interface_version: int = INTERFACE_VERSION,
    ) -> None:
        if robot.n_cables > MAX_CABLES:
            raise InputError(
                f"robot: {robot.n_cables} cables, the PLC interface carries at most {MAX_CABLES}"
            )
        if not speed > 0:
            raise InputError(f"speed: must be > 0, got {speed}")
        pose = np.zeros(6) if initial_pose is None else pose6(initial_pose, "initial_pose")
        self.robot = robot
        self.plant: Plant = plant if plant is not None else RecordingPlant(robot.ik(pose))
        self.port = port
        self.ip_address = ip_address
        self.ams_net_id = ams_net_id
        self.ams_port = ams_port
        self.speed = float(speed)
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.max_batch = int(max_batch)
        self.boot_id = random.randrange(1, 2**32)
        self.dropped_cycles = 0
        self._logic = _Logic(robot, self.plant, pose, self.boot_id)
        self._handler = _Handler()
        self._cmd_var = _make_variable(
            SYM_COMMAND, ctypes.sizeof(CableRefCommand), "ST_CableRefCommand"
        )
        self._status_var = _make_variable(
            SYM_STATUS, ctypes.sizeof(CableRefStatus), "ST_CableRefStatus"
        )
        self._hb_var = _make_variable(SYM_PC_HEARTBEAT, 4, "UDINT")
        self._version_var = _make_variable(SYM_INTERFACE_VERSION, 4, "UDINT")
        self._version_var.value = struct.pack("<I", interface_version)
        for v in (self._cmd_var, self._status_var, self._hb_var, self._version_var):
            self._handler.add_variable(v)
        self._publish()
        self._server: AdsTestServer | None = None
        self._thread: threading.Thread | None = None
        self._run = threading.Event()
        self._lock = threading.Lock()

    # --- lifecycle
    @property
    def address(self) -> dict[str, Any]:
        """Keyword arguments for :class:`~cableref.plc.bridge.AdsController`."""
        return {
            "ams_net_id": self.ams_net_id,
            "ams_port": self.ams_port,
            "ip_address": self.ip_address,
        }

    def __repr__(self) -> str:
        return f"SimulatedPlc({self.ip_address}:{self.port}, ams {self.ams_net_id}:{self.ams_port})"

    def start(self) -> SimulatedPlc:
        if self._thread is not None:
            return self
        self._start_server()
        self._run.set()
        self._thread = threading.Thread(target=self._loop, name="simplc-cycle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._run.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._stop_server()

    def __enter__(self) -> SimulatedPlc:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def _start_server(self) -> None:
        try:
            server = AdsTestServer(
                handler=self._handler, ip_address=self.ip_address, port=self.port, logging=False
            )
        except OSError as exc:
            raise PlcError(
                f"simulated PLC: cannot listen on {self.ip_address}:{self.port} ({exc}); "
                f"is another ADS server running? (ADS error {PLC_REPORTED})"
            ) from exc
        server.request_history = collections.deque(maxlen=64)
        server.server.listen(5)  # listen before the thread runs: no refused first connect
        server.start()
        self._server = server

    def _stop_server(self) -> None:
        if self._server is not None:
            self._server.close()
            self._server.join(timeout=1.0)
            self._server = None

    def restart_server(self, downtime_s: float = 0.0) -> None:
        """Close the ADS server (dropping every connection) and open a new one; the PLC keeps
        running (its state and the move survive, as with a router restart)."""
        self._stop_server()
        if downtime_s > 0:
            time.sleep(downtime_s)
        self._start_server()

    def wait_port_free(self, timeout_s: float = 2.0) -> None:
        """Block until nothing listens on the port any more (for tests that restart)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex((self.ip_address, self.port)) != 0:
                    return
            time.sleep(0.01)

    # --- inspection
    def status(self) -> CableRefStatus:
        """A copy of the published status."""
        return CableRefStatus.from_buffer_copy(self._status_var.value)

    @property
    def latched(self) -> list[LatchedCommand]:
        with self._lock:
            return list(self._logic.latched)

    @property
    def moves_started(self) -> list[tuple[int, int]]:
        """``(seq, command)`` of every move the PLC started."""
        with self._lock:
            return list(self._logic.moves_started)

    @property
    def cycles(self) -> int:
        return self._logic.cycles

    def halt(self) -> None:
        """Halt from the PLC side (like an operator's stop)."""
        with self._lock:
            self._logic.halt()
            self._publish()

    # --- the cycle
    def _publish(self) -> None:
        st = self._logic.st
        st.heartbeat = self._logic.cycles & 0xFFFFFFFF
        act = self.plant.actual_lengths()
        st.lengths_act[: self._logic.m] = [float(v) for v in act]
        self._status_var.value = bytes(st)

    def _loop(self) -> None:
        period = CYCLE_S / self.speed
        t0 = time.monotonic()
        done = 0
        last_hb = self._hb_var.value
        last_hb_change = t0
        last_seq = self._logic.st.seq_ack
        while self._run.is_set():
            now = time.monotonic()
            due = int((now - t0) / period) - done
            if due <= 0:
                time.sleep(max(period - (now - t0 - done * period), 0.0002))
                continue
            if due > self.max_batch:
                self.dropped_cycles += due - self.max_batch
                done += due - self.max_batch
                due = self.max_batch
            hb = self._hb_var.value
            if hb != last_hb:
                last_hb, last_hb_change = hb, now
            with self._lock:
                logic = self._logic
                logic.st.pc_heartbeat = struct.unpack("<I", hb)[0]
                if logic.st.seq_ack != last_seq:
                    last_seq, last_hb_change = logic.st.seq_ack, now
                if now - last_hb_change > self.heartbeat_timeout_s:
                    logic.heartbeat_lost()
                for _ in range(due):
                    logic.cycles += 1
                    logic.check_mailbox(self._cmd_var.value)
                    logic.step_motion()
                self._publish()
            done += due


__all__ = ["DEFAULT_PORT", "LatchedCommand", "Plant", "RecordingPlant", "SimulatedPlc"]
