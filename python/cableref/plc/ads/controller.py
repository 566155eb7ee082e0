""":class:`AdsController`: the TwinCAT PLC over ADS, as the procedure's ``Controller``.

It composes the parts of the bridge, one job each: the link (:mod:`~cableref.plc.ads.link`:
connection, handles, reconnects), the heartbeat (:mod:`~cableref.plc.ads.heartbeat`), the
commands and their acknowledgement (:mod:`~cableref.plc.ads.commands`) and the set-point
stream (:mod:`~cableref.plc.ads.streaming`). Making one does no I/O: :meth:`~AdsController.open`
(or ``with``, or :meth:`AdsController.connect`) connects, as a pyads ``Connection`` does.

One PLC obeys one client: the controller claims the PLC when it opens (CLAIM) and releases it
when it closes (RELEASE); a controller that finds the PLC claimed by another live client is
refused before it writes anything, naming the owner; a reconnect keeps the claim (the PLC frees
it only after ``OWNER_TIMEOUT_MS`` of silence, longer than the reconnect window). A changed
``boot_id`` (the PLC restarted) ends the move with a :class:`PlcError`.

Modes: ``"pose"`` sends MOVE_POSE (target pose and duration; the PLC interpolates and runs its
IK, as the IPAnema 3 CNC does); ``"cables"`` samples the septic trajectory at 1 ms (Rust core)
and streams the set-points in chunks of one request each, paced by the PLC's ring read index.
"""

from __future__ import annotations

import ctypes
import random
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
import pyads
from numpy.typing import ArrayLike

from cableref.base.arrays import F64, pose6
from cableref.base.domain import HaltResult
from cableref.base.errors import CablerefError, InputError
from cableref.plc.ads.commands import CommandChannel, Fill, simple_command
from cableref.plc.ads.errors import AdsPlcError, default_client_name
from cableref.plc.ads.heartbeat import Heartbeat
from cableref.plc.ads.link import AdsLink
from cableref.plc.ads.settings import AdsSettings
from cableref.plc.ads.streaming import SetpointStream
from cableref.plc.adslib_output import CAPTURE
from cableref.plc.interface import (
    ADSERR_CLIENT_SYNCTIMEOUT,
    CLIENT_NAME_BYTES,
    CYCLE_S,
    MAX_CABLES,
    SYM_COMMAND,
    CableRefCommand,
    CableRefStatus,
    Command,
    State,
)
from cableref.robot import Robot
from cableref.robot.trajectory import Trajectory

#: What a command that needs the pose says when the PLC does not know it, and how to recover.
POSE_UNKNOWN = (
    "the PLC does not know its pose (a streamed move was stopped part-way): re-reference it "
    "from its cable set-points with `cableref plc reset`"
)
#: RMS residual (m) above which the forward kinematics of the held set-points is no pose.
REREFERENCE_MAX_RESIDUAL_M = 1e-6


@dataclass
class _Move:
    seq: int
    trajectory: Trajectory
    mode: str
    total: int


class AdsController:
    """The TwinCAT PLC over ADS, as a procedure ``Controller``; no I/O until :meth:`open`.

    ``robot``: the nominal robot (must match the PLC's cable count). ``settings``: where the PLC
    is and the bridge's timing (:class:`~cableref.plc.ads.settings.AdsSettings`; default: a PLC
    on this machine). ``claim``: take the PLC's claim at ``open()`` (the default: the controller
    commands); ``False`` opens an observer that reads the status and sends nothing (``cableref
    plc status``). ``client_name``: how other clients' refusals name this one (default ``host
    pid N``, ASCII, at most 32 bytes).

    While it is open, AdsLib's own output on file descriptor 2 is captured and logged at debug
    level (:mod:`cableref.plc.adslib_output`): an ADS failure reaches the user as the one
    :class:`AdsPlcError` the bridge raises.
    """

    def __init__(
        self,
        robot: Robot,
        settings: AdsSettings | None = None,
        *,
        claim: bool = True,
        client_name: str | None = None,
    ) -> None:
        if robot.n_cables > MAX_CABLES:
            raise InputError(
                f"robot: {robot.n_cables} cables, the PLC interface carries at most {MAX_CABLES}"
            )
        if settings is not None and not isinstance(settings, AdsSettings):
            raise InputError(f"settings: expected AdsSettings, got {type(settings).__name__}")
        name = default_client_name() if client_name is None else str(client_name)
        raw_name = name.encode("ascii", "replace")
        if not raw_name or len(raw_name) > CLIENT_NAME_BYTES:
            raise InputError(
                f"client_name: 1 to {CLIENT_NAME_BYTES} ASCII characters, got {client_name!r}"
            )
        self._robot = robot
        self.settings = settings or AdsSettings()
        self.mode = self.settings.mode
        #: This controller on the PLC: every command and heartbeat carries it (never 0).
        self.client_id = random.randrange(1, 2**32)
        self.client_name = name
        self.claim = bool(claim)
        self._m = robot.n_cables
        self._link = AdsLink(self.settings)
        self._commands = CommandChannel(self._link, self._m, self.client_id, raw_name, claim=claim)
        self._link.after_reconnect = self._commands.lost_claim
        self._heartbeat = Heartbeat(self._link, self.client_id, write=self.claim)
        self._streaming = SetpointStream(self._link, self._commands, self._m)
        self._move: _Move | None = None
        self._pose_override: F64 | None = None
        # a move was sent and not yet seen to end: halt() has something to stop
        self._moving = False
        self._captured = False

    @classmethod
    def connect(
        cls,
        robot: Robot,
        settings: AdsSettings | None = None,
        *,
        claim: bool = True,
        client_name: str | None = None,
        **changes: Any,
    ) -> AdsController:
        """An open controller: ``settings`` (default :class:`AdsSettings`) with ``changes``
        (fields of the settings, e.g. ``timeout_s=5.0``)."""
        base = settings or AdsSettings()
        ctrl = cls(
            robot,
            base.replace(**changes) if changes else base,
            claim=claim,
            client_name=client_name,
        )
        ctrl.open()
        return ctrl

    # --- protocol properties
    @property
    def robot(self) -> Robot:
        return self._robot

    @property
    def address(self) -> str:
        return self.settings.address

    @property
    def reconnects(self) -> int:
        """How often the link was lost and made again."""
        return self._link.reconnects

    def __repr__(self) -> str:
        return f"AdsController({self.address}, mode={self.mode!r})"

    # --- connection ----------------------------------------------------------------------------
    def open(self) -> None:
        """Connect, acquire handles, read the status (one attempt bounded by ``timeout_s``),
        claim the PLC (unless observing) and start the heartbeat. Nothing when already open."""
        if self._link.connected:
            return
        if not self._captured:
            CAPTURE.acquire()
            self._captured = True
        try:
            if self.settings.local_ams_net_id is not None:
                pyads.set_local_address(self.settings.local_ams_net_id)
            self._open_link()
        except BaseException:
            self._release_capture()
            raise

    def _open_link(self) -> None:
        st = self._link.connect()
        if st.n_cables != self._m:
            self.close()
            raise AdsPlcError(
                f"connecting to the PLC at {self.address}",
                f"the PLC drives {st.n_cables} cables, the robot has {self._m}",
            )
        self._link.boot_id = st.boot_id
        if self.claim:
            try:
                self._commands.take_claim(st)
            except BaseException:
                self.close()
                raise
        self._heartbeat.start()

    def close(self) -> None:
        """Release the claim (RELEASE: the PLC halts a running move), stop the heartbeat and
        disconnect. Without a link the release is skipped: the PLC halts a move after its
        heartbeat timeout and frees the claim after ``OWNER_TIMEOUT_MS``."""
        self._streaming.stop(self.settings.timeout_s)
        self._commands.release()
        self._heartbeat.stop()
        self._link.close()
        self._release_capture()

    def _release_capture(self) -> None:
        if self._captured:
            self._captured = False
            CAPTURE.release()

    def __enter__(self) -> AdsController:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # --- low-level access
    def status(self) -> CableRefStatus:
        """Read the PLC status (one request by handle)."""
        return self._link.status()

    def snapshot(self) -> tuple[CableRefStatus, CableRefCommand]:
        """Status and command mailbox in one sum read."""
        return self._link.snapshot()

    def write_mailbox_bytes(self, data: bytes) -> None:
        """Write raw bytes at the start of the mailbox (diagnostics: a torn write is a prefix)."""
        buf = (ctypes.c_ubyte * len(data)).from_buffer_copy(data)
        self._link.write("writing the mailbox", SYM_COMMAND, buf)

    def pause_heartbeat(self, paused: bool = True) -> None:
        """Stop (or resume) writing the PC heartbeat: for tests of the PLC's watchdog."""
        self._heartbeat.pause(paused)

    def _send(self, fill: Fill, action: str, prev: CableRefStatus | None = None) -> CableRefStatus:
        """One command and its acknowledgement (:meth:`CommandChannel.send`)."""
        return self._commands.send(fill, action, prev)

    def _raise_link_errors(self) -> None:
        if self._link.fatal is not None:
            raise self._link.fatal
        if self._heartbeat.error is not None:
            raise self._heartbeat.error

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
            raise AdsPlcError("reading the commanded pose", POSE_UNKNOWN)
        return self._pose_override.copy()

    def is_idle(self) -> bool:
        if self._streaming.running:
            return False
        idle = bool(self.status().state != State.BUSY)
        if idle:
            self._moving = False
        return idle

    def move_along(self, trajectory: Trajectory) -> None:
        """Check ``trajectory`` and start it; returns once the PLC has accepted the move."""
        self._check_move(trajectory)
        trajectory.check(CYCLE_S)  # TrajectoryError before anything is sent
        self._streaming.begin()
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
        st = self._streaming.send_chunk(lengths, 0, trajectory)
        self._move = _Move(st.seq_ack, trajectory, "cables", total)
        self._pose_override = None
        if st.ring_write < total:
            self._streaming.start(lengths, trajectory, st)

    def _check_move(self, trajectory: Trajectory) -> None:
        """Everything a move needs before anything is sent (InputError, AdsPlcError)."""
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
        self._streaming.raise_error()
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
        if gap > self.settings.pose_tolerance:
            raise InputError(
                f"trajectory: starts {gap:.3g} away from the commanded pose "
                f"{np.round(pose, 6).tolist()}: plan it from commanded_pose()"
            )

    def wait_idle(self, timeout_s: float) -> None:
        """Block until the move has ended; ``PlcError`` on timeout, PLC error or link loss."""
        deadline = time.monotonic() + float(timeout_s)
        if not self._streaming.join(deadline - time.monotonic()):
            raise AdsPlcError("waiting for the move", f"still streaming after {timeout_s:g} s")
        self._streaming.raise_error()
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
        self._streaming.stop(self.settings.timeout_s)
        if not self._moving:
            return "not_needed"
        if self._link.fatal is not None or self._link.dead is not None:
            return "timed_out"
        try:
            self._send(simple_command(Command.HALT), "sending HALT")
        except AdsPlcError:
            return "timed_out"
        self._moving = False
        return "acknowledged"

    def reset(self) -> None:
        """Acknowledge a PLC error (RESET): ERROR -> IDLE."""
        self._heartbeat.clear_error()
        self._send(simple_command(Command.RESET), "sending RESET")

    def set_pose(self, pose: ArrayLike) -> None:
        """SET_POSE: tell the PLC its commanded pose ``[x, y, z, a, b, c]`` (m, rad) while
        nothing moves; ``pose_valid`` is then TRUE. Nothing moves: the pose must be that of the
        set-points the PLC holds (:meth:`rereference` computes it)."""
        p = [float(v) for v in pose6(pose, "pose")]

        def fill(c: CableRefCommand) -> None:
            c.command = Command.SET_POSE
            c.target_pose[:] = p

        self._send(fill, "sending SET_POSE")
        self._pose_override = None

    def rereference(self) -> F64:
        """Re-reference a PLC that does not know its pose (a streamed move stopped part-way):
        the forward kinematics of the cable set-points it holds (``lengths_cmd``, from its last
        pose as the guess), sent with SET_POSE. Returns the pose; AdsPlcError when the
        set-points have no pose (the FK residual is above 1 um) or a move runs."""
        action = "re-referencing the pose"
        st = self.status()
        if st.state == State.BUSY:
            raise AdsPlcError(action, "a move is running: halt it first")
        lengths = np.array(st.lengths_cmd[: self._m], dtype=np.float64)
        guess = np.array(st.pose[:], dtype=np.float64)
        if not np.all(np.isfinite(lengths)) or self._robot.limit_violation(lengths) is not None:
            raise AdsPlcError(
                action,
                "the PLC holds set-points outside the cable limits "
                f"({np.round(lengths, 6).tolist()} m): home the machine on its CNC",
            )
        try:
            sol = self._robot.fk_solve(lengths, guess if np.all(np.isfinite(guess)) else None)
        except CablerefError as exc:
            raise AdsPlcError(action, f"no forward kinematics of the set-points: {exc}") from exc
        if not sol.residual_rms_m <= REREFERENCE_MAX_RESIDUAL_M:
            raise AdsPlcError(
                action,
                f"the set-points the PLC holds have no pose (FK residual "
                f"{sol.residual_rms_m * 1e6:.3g} um RMS): home the machine on its CNC",
            )
        self.set_pose(sol.pose)
        return np.asarray(sol.pose, dtype=np.float64)
