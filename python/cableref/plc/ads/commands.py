"""Commands and their acknowledgement: one command in one request (the mailbox with head = tail
= sequence number), then the status polled until ``seq_ack`` names it.

A command is written again only while the PLC has not acknowledged its sequence number, and
the PLC latches each sequence number once, so a reconnect never sends a move twice nor loses
one. One PLC obeys one client: every command carries the controller's ``client_id`` and name;
a command is never written while the status names another live owner (the owner's mailbox is
never overwritten), and one whose number another client's refused command took is sent again,
numbered anew.
"""

from __future__ import annotations

import ctypes
import threading
import time
from collections.abc import Callable

import numpy as np

from cableref.base.arrays import F64
from cableref.plc.ads.errors import AdsPlcError, owner_text, refusal
from cableref.plc.ads.link import AdsLink
from cableref.plc.interface import (
    ADSERR_CLIENT_SYNCTIMEOUT,
    SYM_COMMAND,
    CableRefCommand,
    CableRefStatus,
    Command,
    PlcErrorId,
    State,
)

#: How often a command is sent again under a new number after another client's refused command
#: took its number (each time the PLC changed nothing).
OVERTAKEN_RETRIES = 3

#: Fills the command's fields (the channel sets sequence numbers, cable count and client).
Fill = Callable[[CableRefCommand], None]


class _Overtaken(Exception):
    """The PLC acknowledged our sequence number for another client's command."""

    def __init__(self, st: CableRefStatus) -> None:
        super().__init__("overtaken")
        self.st = st


class CommandChannel:
    """The command mailbox of one controller (``client_id``, ``client_name_raw``) on ``link``.

    ``claim``: the controller commands (False: an observer, which sends nothing). ``owner``:
    the PLC acknowledged our CLAIM and we have not released it. ``setpoints``: the mailbox's
    set-point values as an array (a MOVE_CABLES fill writes its chunk there).
    """

    def __init__(
        self, link: AdsLink, n_cables: int, client_id: int, client_name_raw: bytes, *, claim: bool
    ) -> None:
        self._link = link
        self._m = n_cables
        self.client_id = client_id
        self._name_raw = client_name_raw
        self.claim = claim
        self.owner = False
        self._lock = threading.Lock()
        self._cmd = CableRefCommand()
        self.setpoints: F64 = np.ctypeslib.as_array(self._cmd.setpoints)

    def lost_claim(self, st: CableRefStatus, action: str) -> AdsPlcError | None:
        """After a reconnect: the error when another client claimed the PLC meanwhile."""
        if self.owner and st.owner_id not in (0, self.client_id):
            self.owner = False
            return AdsPlcError(
                action,
                f"while the link was down the PLC at {self._link.address} was claimed by "
                f"another client, {owner_text(st)}: nothing more is sent",
                plc_error_id=PlcErrorId.NOT_OWNER,
            )
        return None

    def take_claim(self, st: CableRefStatus) -> None:
        """CLAIM, unless the status already names another live owner (then nothing is
        written: the owner's mailbox is never overwritten)."""
        self.send(
            simple_command(Command.CLAIM), f"connecting to the PLC at {self._link.address}", st
        )
        self.owner = True

    def release(self) -> None:
        """RELEASE (the PLC halts a running move) while we own the PLC and the link lives;
        without a link the PLC frees the claim itself once the heartbeat is silent."""
        if not self.owner:
            return
        self.owner = False
        if self._link.usable:
            try:
                self.send(simple_command(Command.RELEASE), "releasing the PLC")
            except AdsPlcError:
                pass

    def send(self, fill: Fill, action: str, prev: CableRefStatus | None = None) -> CableRefStatus:
        """Write one command (head = tail = seq_ack + 1) in one request and wait for its ack.

        ``prev``: a status read after the previous command's acknowledgement (saves a read).
        """
        if not self.claim:
            raise AdsPlcError(
                action, "this AdsController only observes the PLC (claim=False): it sends nothing"
            )
        with self._lock:
            if prev is None:
                prev = self._link.status()
            for _ in range(OVERTAKEN_RETRIES + 1):
                if prev.owner_id not in (0, self.client_id):
                    # another live client holds the PLC: writing the mailbox could overwrite
                    # its command before the PLC latched it; the PLC would refuse ours anyway
                    raise refusal(action, prev)
                seq = (prev.seq_ack + 1) & 0xFFFFFFFF or 1
                self._fill(fill, seq)
                known = (prev.error_id, prev.error_seq) if prev.state == State.ERROR else None
                try:
                    return self._write_and_ack(seq, action, known)
                except _Overtaken as o:
                    prev = self._overtaken(o.st, seq, action)
            raise AdsPlcError(
                action,
                f"another client's refused commands took our sequence number "
                f"{OVERTAKEN_RETRIES + 1} times in a row (last client id {prev.ack_client:#010x})",
                plc_error_id=PlcErrorId.NOT_OWNER,
            )

    def _fill(self, fill: Fill, seq: int) -> None:
        cmd = self._cmd
        ctypes.memset(ctypes.addressof(cmd), 0, ctypes.sizeof(cmd))
        fill(cmd)
        cmd.n_cables = self._m
        cmd.client_id = self.client_id
        cmd.client_name[: len(self._name_raw)] = list(self._name_raw)
        cmd.head = cmd.tail = seq

    def _overtaken(self, st: CableRefStatus, seq: int, action: str) -> CableRefStatus:
        """Another client's command took our number ``seq``: the status to send it again
        from, when that command was refused (the PLC changed nothing, never latched ours)."""
        if st.owner_id not in (0, self.client_id):
            raise refusal(action, st) from None
        if st.ack_result != PlcErrorId.NOT_OWNER:
            raise AdsPlcError(
                action,
                f"the PLC latched command seq {seq} of another client (id "
                f"{st.ack_client:#010x}) instead of ours",
                plc_error_id=st.ack_result,
            ) from None
        return st

    def _write_and_ack(
        self, seq: int, action: str, known_error: tuple[int, int] | None = None
    ) -> CableRefStatus:
        """Write, then poll the status until ``seq_ack == seq``; ``known_error``: an error the
        PLC reported before this write (a torn earlier write with the same number)."""
        self._link.write(action, SYM_COMMAND, self._cmd)
        timeout_s = self._link.settings.timeout_s
        deadline = time.monotonic() + timeout_s
        while True:
            st = self._link.status()
            if st.seq_ack == seq:
                return self._acknowledged(st, seq, action)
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
                    f"command seq {seq} not acknowledged within {timeout_s:g} s "
                    f"(PLC acknowledged seq {st.seq_ack}, PLC heartbeat {st.heartbeat})",
                    ADSERR_CLIENT_SYNCTIMEOUT,
                )
            time.sleep(0.0002)

    def _acknowledged(self, st: CableRefStatus, seq: int, action: str) -> CableRefStatus:
        if st.ack_client != self.client_id:
            raise _Overtaken(st)
        if st.ack_result == PlcErrorId.NOT_OWNER:
            raise refusal(action, st)
        if st.state == State.ERROR and st.error_seq == seq:
            raise AdsPlcError(
                action, f"the PLC rejected command seq {seq}", plc_error_id=st.error_id
            )
        return st


def simple_command(command: Command) -> Fill:
    """The fill of a command without arguments (CLAIM, RELEASE, HALT, RESET)."""

    def fill(c: CableRefCommand) -> None:
        c.command = command

    return fill
