"""The simulated PLC: the ADS symbols of ``GVL_CableRef`` served over AMS/TCP as TwinCAT 3.1
serves them (:mod:`cableref.plc.ams`), and the shipped ``FB_CableRefBridge`` (``plc/CableRef``,
translated from its Structured Text once at start-up by :mod:`cableref.plc.st`) called once per
1 ms cycle, driving a pluggable :class:`Plant`. The
CNC behind ``I_CableRefCnc`` is :class:`TrajectoryCnc` (the nominal robot's ``Trajectory``).
There is one implementation of the PLC logic: the Structured Text.

The ADS server (:class:`~cableref.plc.ams.AmsServer`, one AMS net id and port: the cell's) serves
the GVLs' memory itself, the ctypes structures the FB runs on, in index group 0x4040 at the
offsets of their declared types: every request runs under the PLC's lock, between two cycles, so
a write shorter than a variable overwrites only its first bytes (a torn write leaves
``head != tail`` as on a real PLC) and a sum read is one snapshot. ADS STOP stops the cycle.

The thread plays MAIN: it runs cycles of 1 ms in virtual time: it sleeps, then runs every cycle
that is due in one batch (at ``speed`` times real time; a batch is capped, the excess is dropped
and counted in :attr:`SimulatedPlc.dropped_cycles`). The FB counts its heartbeat timeout in
cycles: ``heartbeat_timeout_s`` sets ``HEARTBEAT_TIMEOUT_MS`` to that wall time at ``speed``,
``owner_timeout_s`` likewise ``OWNER_TIMEOUT_MS`` (the owner silence that frees its claim).
"""

from __future__ import annotations

import errno
import math
import random
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from cableref.base.arrays import F64, pose6
from cableref.base.errors import CablerefError, ConfigError, InputError, PlcError, TrajectoryError
from cableref.plc.ams import AdsDevice, AmsServer, SymbolTable
from cableref.plc.ams.protocol import parse_net_id
from cableref.plc.interface import (
    CYCLE_S,
    HEARTBEAT_TIMEOUT_MS,
    INTERFACE_VERSION,
    MAX_CABLES,
    OWNER_TIMEOUT_MS,
    PLC_REPORTED,
    SYM_COMMAND,
    SYM_PC_HEARTBEAT,
    CableRefStatus,
    PlcErrorId,
)
from cableref.plc.project import default_project
from cableref.plc.st import StInstance, StRuntimeError, build_project
from cableref.robot import Robot
from cableref.robot.trajectory import Trajectory

DEFAULT_PORT = 48898
#: The function block the simulated PLC runs.
FB_NAME = "FB_CableRefBridge"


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


# --- the PLC logic: the shipped FB_CableRefBridge, translated from its Structured Text ----------
@dataclass(frozen=True)
class LatchedCommand:
    """One command the simulated PLC latched (for tests and diagnostics)."""

    seq: int
    command: int
    chunk_start: int
    chunk_count: int
    error_id: int  # the command's result (ack_result): NONE, NOT_OWNER or the error it raised
    client_id: int = 0


class TrajectoryCnc:
    """``I_CableRefCnc`` in Python: MOVE_POSE samples a :class:`~cableref.Trajectory` of the
    nominal robot at 1 ms (the IPAnema 3 CNC interpolates the septic move and runs the pulley IK).

    The methods mirror the interface's: inputs as keywords, and a method with ``VAR_OUTPUT``
    returns ``(result, output1, output2, ...)`` in declaration order.
    """

    def __init__(self, robot: Robot, pose: F64) -> None:
        self.robot = robot
        self.m = robot.n_cables
        self.pose = pose.copy()
        self._poses: list[list[float]] = []
        self._lengths: list[list[float]] = []
        self._k = 0

    def _padded(self, lengths: F64) -> list[float]:
        out = [0.0] * MAX_CABLES
        out[: self.m] = [float(v) for v in lengths]
        return out

    def GetPose(self) -> tuple[bool, list[float], list[float]]:  # noqa: N802 - the ST name
        return True, [float(v) for v in self.pose], self._padded(self.robot.ik(self.pose))

    def StartMove(  # noqa: N802 - the ST name
        self,
        aStart: list[float],
        aTarget: list[float],
        fDuration: float,  # noqa: N803
    ) -> tuple[int, int]:
        start = np.array(aStart, dtype=np.float64)
        target = np.array(aTarget, dtype=np.float64)
        if not (math.isfinite(fDuration) and np.all(np.isfinite(target))):
            return PlcErrorId.BAD_POSE, 0
        try:
            samples = Trajectory(self.robot, start, target, duration=fDuration).sample(CYCLE_S)
        except TrajectoryError:
            return PlcErrorId.LIMITS, 0
        except CablerefError:
            return PlcErrorId.BAD_POSE, 0
        self._poses = samples.poses.tolist()
        self._lengths = [self._padded(row) for row in samples.lengths]
        self._k = 0
        return PlcErrorId.NONE, len(self._poses)

    def Step(self) -> tuple[bool, list[float], list[float]]:  # noqa: N802 - the ST name
        k = min(self._k, len(self._poses) - 1)
        self._k += 1
        return self._k < len(self._poses), self._poses[k], self._lengths[k]

    def Stop(self) -> None:  # noqa: N802 - the ST name
        self._k = len(self._poses)


def port_is_free(ip_address: str, port: int) -> bool:
    """Whether a server could listen on ``ip_address:port`` now.

    A bind probe, not a connect: a connect to a loopback port in the ephemeral range with
    nothing listening can connect the socket to itself and hold the port it probes."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((ip_address, port))
        except OSError:
            return False
    return True


_TCP_STATES = {"01": "ESTABLISHED", "06": "TIME_WAIT", "08": "CLOSE_WAIT"}


def _self_connection_state(port: int) -> str | None:
    """The TCP state of a socket connected to itself on ``port``, if one exists (Linux).

    Port 48898 lies in Linux's ephemeral range (32768-60999): a client that connects to it on
    loopback while no server listens can be handed 48898 as its own port and connect to itself
    (TCP simultaneous open). That socket, and its TIME_WAIT after it closes, keep the port
    from being bound for up to a minute."""
    try:
        text = Path("/proc/net/tcp").read_text(encoding="ascii")
    except OSError:
        return None
    for line in text.splitlines()[1:]:
        fields = line.split()
        if len(fields) > 3 and fields[1] == fields[2] and fields[1].endswith(f":{port:04X}"):
            return _TCP_STATES.get(fields[3], f"state {fields[3]}")
    return None


class SimulatedPlc:
    """A simulated TwinCAT PLC serving ADS (AMS/TCP, :mod:`cableref.plc.ams`), driving ``plant``.

    ``with SimulatedPlc(robot, plant) as plc: AdsController.connect(robot, **plc.address)``.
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
        owner_timeout_s: float = OWNER_TIMEOUT_MS / 1000.0,
        max_batch: int = 200,
        interface_version: int = INTERFACE_VERSION,
        project: Path | None = None,
        bind_timeout_s: float = 2.0,
    ) -> None:
        if robot.n_cables > MAX_CABLES:
            raise InputError(
                f"robot: {robot.n_cables} cables, the PLC interface carries at most {MAX_CABLES}"
            )
        if not speed > 0:
            raise InputError(f"speed: must be > 0, got {speed}")
        try:
            parse_net_id(ams_net_id)
        except ValueError:
            raise InputError(
                f"ams_net_id: {ams_net_id!r} is not an AMS net id (six numbers 0..255, "
                "e.g. 127.0.0.1.1.1)"
            ) from None
        if not 1 <= ams_port <= 65535:
            raise InputError(f"ams_port: must be in 1..65535, got {ams_port}")
        pose = np.zeros(6) if initial_pose is None else pose6(initial_pose, "initial_pose")
        self.robot = robot
        self.plant: Plant = plant if plant is not None else RecordingPlant(robot.ik(pose))
        self.port = port
        self.ip_address = ip_address
        self.ams_net_id = ams_net_id
        self.ams_port = ams_port
        self.speed = float(speed)
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.owner_timeout_s = float(owner_timeout_s)
        self.max_batch = int(max_batch)
        self.bind_timeout_s = float(bind_timeout_s)
        self.boot_id = random.randrange(1, 2**32)
        self.dropped_cycles = 0
        self.fault: StRuntimeError | None = None
        self.cnc = TrajectoryCnc(robot, pose)
        self.project = project or default_project()
        self.fb = self._translate_fb(int(interface_version))
        self._gvl = self.fb.gvl["GVL_CableRef"]
        fbv = self.fb.vars
        fbv.nCables = robot.n_cables
        fbv.nBootId = self.boot_id
        for i, (lo, hi) in enumerate(robot.length_limits):
            fbv.aLimitMin[i], fbv.aLimitMax[i] = float(lo), float(hi)
        self._setpoints = np.ctypeslib.as_array(fbv.aSetpoints)[: robot.n_cables]
        self._cycles = 0
        self._latched: list[LatchedCommand] = []
        self._moves: list[tuple[int, int]] = []
        self._halt_request = False
        self._lock = threading.RLock()
        self.symbols = SymbolTable(self.fb.gvl, self._declared)
        self.ads = AdsDevice(self.symbols, self._lock, lambda: self._cycles)
        self._run_cycles(1)  # the first cycle (GetPose): a client never sees an empty status
        self._server: AmsServer | None = None
        self._thread: threading.Thread | None = None
        self._run = threading.Event()

    def _translate_fb(self, interface_version: int) -> StInstance:
        """The shipped FB, translated once; the heartbeat timeout (a count of cycles on the PLC)
        is ``heartbeat_timeout_s`` of wall time at this speed; so is the owner's."""
        constants = {
            "GVL_CableRefParams.HEARTBEAT_TIMEOUT_MS": max(
                round(self.heartbeat_timeout_s * self.speed / CYCLE_S), 1
            ),
            "GVL_CableRefParams.OWNER_TIMEOUT_MS": max(
                round(self.owner_timeout_s * self.speed / CYCLE_S), 1
            ),
            "GVL_CableRefParams.INTERFACE_VERSION": interface_version,
        }
        if not self.project.is_file():
            # the project ships in the source tree (plc/), not inside the wheel
            raise ConfigError(
                f"simulated PLC: no TwinCAT project at {self.project}; pass project= the "
                "CableRef.plcproj of a cableref checkout"
            )
        fb = build_project(self.project, FB_NAME, {"ipCnc": self.cnc}, constants)
        #: the GVLs' variables and their declared types: the ADS symbols
        self._declared = fb.gvl_declared
        return fb

    # --- lifecycle
    @property
    def address(self) -> dict[str, Any]:
        """Keyword arguments for :meth:`cableref.plc.AdsController.connect`."""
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
        # A server closed a moment ago can hold the port until its accept thread leaves
        # select() (the kernel keeps the listening socket while a thread polls it): a new
        # boot on the same port retries for a bounded window, like a PLC waiting for its
        # network, before it reports the port as taken.
        deadline = time.monotonic() + self.bind_timeout_s
        while True:
            try:
                server = AmsServer(
                    self.ads, self.ip_address, self.port, self.ams_net_id, self.ams_port
                )
                break
            except OSError as exc:
                if exc.errno != errno.EADDRINUSE or time.monotonic() >= deadline:
                    held = _self_connection_state(self.port)
                    why = (
                        f"a loopback client connected to itself on port {self.port} (TCP "
                        f"{held}: the port stays taken for up to 60 s); keep the kernel from "
                        "handing it out as an ephemeral port: sysctl -w "
                        f"net.ipv4.ip_local_reserved_ports={self.port}"
                        if held
                        else "is another ADS server running?"
                    )
                    raise PlcError(
                        f"simulated PLC: cannot listen on {self.ip_address}:{self.port} ({exc}); "
                        f"{why} (ADS error {PLC_REPORTED})"
                    ) from exc
                time.sleep(0.05)
        self._server = server.start()  # listening since it was made: no refused first connect

    def _stop_server(self) -> None:
        if self._server is not None:
            self._server.close()
            self._server = None

    def restart_server(self, downtime_s: float = 0.0) -> None:
        """Close the ADS server (dropping every connection) and open a new one; the PLC keeps
        running (its state and the move survive, as with a router restart)."""
        self._stop_server()
        if downtime_s > 0:
            time.sleep(downtime_s)
        self._start_server()

    def wait_port_free(self, timeout_s: float = 2.0) -> None:
        """Block until the port can be bound again (for tests that restart)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not port_is_free(self.ip_address, self.port):
            time.sleep(0.01)

    # --- inspection
    def status(self) -> CableRefStatus:
        """A copy of the published status."""
        with self._lock:
            return CableRefStatus.from_buffer_copy(self._gvl.stStatus)

    @property
    def latched(self) -> list[LatchedCommand]:
        with self._lock:
            return list(self._latched)

    @property
    def moves_started(self) -> list[tuple[int, int]]:
        """``(seq, command)`` of every move the PLC started."""
        with self._lock:
            return list(self._moves)

    @property
    def cycles(self) -> int:
        return self._cycles

    @property
    def running(self) -> bool:
        """Whether the PLC is in RUN (ADS WriteControl STOP stops it, RUN resumes)."""
        return self.ads.running

    def halt(self) -> None:
        """Halt from the PLC side (like an operator's stop): ``bOperatorHalt`` for one cycle."""
        with self._lock:
            self._halt_request = True
            self._run_cycles(1)
        self._notify()

    def step(self, n: int = 1) -> None:
        """Run ``n`` cycles now (tests drive the FB this way, with the thread not started)."""
        with self._lock:
            self._run_cycles(int(n))
        self._notify()

    def write(self, symbol: str, data: bytes) -> None:
        """Write ``data`` at the start of ``symbol``, as an ADS write does (a short write keeps
        the rest: a torn mailbox)."""
        if symbol not in (SYM_COMMAND, SYM_PC_HEARTBEAT):
            raise InputError(f"symbol: {symbol!r} is not written by the PC")
        with self._lock:
            place = self.symbols.resolve(symbol)
            if len(data) > place.size:
                raise InputError(f"{symbol}: {len(data)} bytes into {place.size}")
            self.symbols.write(place.offset, bytes(data))

    # --- the cycle
    def _notify(self) -> None:
        """Send the device notifications that are due (outside the lock)."""
        with self._lock:
            due = self.ads.due_notifications()
        for peer, frame in due:
            peer.send(frame)

    def _let_ads_in(self) -> None:
        """Between two cycles of a batch: release the lock while ADS requests wait for it (at
        most 5 ms), as TwinCAT serves ADS between cycles; without it a PLC catching up could
        keep a heartbeat write out for a whole batch (the caller holds the lock once)."""
        self._lock.release()
        try:
            deadline = time.monotonic() + 0.005
            while self.ads.waiting and time.monotonic() < deadline:
                time.sleep(0.0001)
        finally:
            self._lock.acquire()

    def _run_cycles(self, n: int, *, let_ads_in: bool = False) -> None:
        """``n`` calls of the FB, as MAIN does (the caller holds the lock; with ``let_ads_in``
        ADS requests that wait run between two cycles)."""
        gvl, fbv, st = self._gvl, self.fb.vars, self._gvl.stStatus
        fbv.aActualLengths[: self.robot.n_cables] = [float(v) for v in self.plant.actual_lengths()]
        for _ in range(n):
            if let_ads_in and self.ads.waiting:
                self._let_ads_in()
                if not self.ads.running:
                    break  # a WriteControl STOP came in: the batch ends here
            fbv.bOperatorHalt = self._halt_request
            self._halt_request = False
            seq, move = st.seq_ack, st.move_seq
            self.fb.cycle()
            self._cycles += 1
            if fbv.bNewSetpoint:
                self.plant.command_lengths(self._setpoints.copy())
            if st.seq_ack != seq:
                cmd = gvl.stCommand
                self._latched.append(
                    LatchedCommand(
                        st.seq_ack,
                        cmd.command,
                        cmd.chunk_start,
                        cmd.chunk_count,
                        st.ack_result,
                        cmd.client_id,
                    )
                )
            if st.move_seq != move:
                self._moves.append((st.move_seq, st.active_command))

    def _loop(self) -> None:
        period = CYCLE_S / self.speed
        t0 = time.monotonic()
        done = 0
        while self._run.is_set():
            now = time.monotonic()
            if not self.ads.running:  # ADS STOP: no cycle runs; RUN resumes without catching up
                t0, done = now, 0
                self._notify()
                time.sleep(period)
                continue
            due = int((now - t0) / period) - done
            if due <= 0:
                time.sleep(max(period - (now - t0 - done * period), 0.0002))
                continue
            if due > self.max_batch:
                self.dropped_cycles += due - self.max_batch
                done += due - self.max_batch
                due = self.max_batch
            with self._lock:
                try:
                    self._run_cycles(due, let_ads_in=True)
                except StRuntimeError as exc:
                    # the PLC stops with an exception: its heartbeat stands still (the bridge's
                    # watchdog reports it), ReadState reads STOP; the error stays in .fault
                    self.fault = exc
                    self.ads.faulted = True
                    return
            self._notify()
            done += due


__all__ = [
    "DEFAULT_PORT",
    "LatchedCommand",
    "Plant",
    "RecordingPlant",
    "SimulatedPlc",
    "TrajectoryCnc",
    "port_is_free",
]
