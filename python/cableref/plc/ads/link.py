"""The link to the PLC: one pyads connection, its handles, and the reconnect recipe.

:class:`AdsLink` connects (bounded by ``timeout_s``), checks the interface version and the
structure sizes, acquires the handles and reads status and mailbox in one sum read. Every
request goes through :meth:`AdsLink.io`: on a link failure it runs the reconnect recipe (close,
open, re-acquire handles) and retries once. The reconnect window is counted from the outage's
first failure, whichever thread met it; once it has passed the link is dead for good and every
request fails at once with the same error. A changed ``boot_id`` (the PLC restarted) is fatal.
"""

from __future__ import annotations

import ctypes
import threading
import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import pyads
from pyads import ADSError
from pyads import constants as ads_const
from pyads.structs import SAdsSumRequest, SAdsSymbolEntry

from cableref.plc.ads.errors import AdsPlcError, ads_code
from cableref.plc.ads.settings import AdsSettings
from cableref.plc.interface import (
    ADSERR_CLIENT_SYNCTIMEOUT,
    ADSERR_DEVICE_SYMBOLNOTFOUND,
    INTERFACE_VERSION,
    SYM_COMMAND,
    SYM_INTERFACE_VERSION,
    SYM_PC_HEARTBEAT,
    SYM_STATUS,
    CableRefCommand,
    CableRefStatus,
)

T = TypeVar("T")

#: AdsLib keeps one TCP connection per route (a PLC answers its requests in order, one per
#: invoke id): every ADS request of this process goes through this lock, one at a time.
ADS_LOCK = threading.RLock()

LINK_ERRORS = (ADSError, RuntimeError, OSError)

#: Checks a status read after a reconnect: the error that ends the controller, or None.
ReconnectCheck = Callable[[CableRefStatus, str], AdsPlcError | None]


class AdsLink:
    """One PLC runtime over ADS (``settings``): requests, handles, the reconnect recipe.

    ``boot_id``: the PLC's boot id when the link was first made (a change is fatal);
    ``fatal``: the error that ended the link for good (a restart, a lost claim); ``dead``: the
    reconnect window passed (detail, ADS code); ``reconnects``: how often the recipe worked.
    """

    def __init__(self, settings: AdsSettings) -> None:
        self.settings = settings
        self.address = settings.address
        self.reconnects = 0
        self.boot_id: int | None = None
        self.fatal: AdsPlcError | None = None
        self.dead: tuple[str, int] | None = None
        #: Called after every successful reconnect (set by the controller: a lost claim).
        self.after_reconnect: ReconnectCheck | None = None
        self._conn: pyads.Connection | None = None
        self._handles: dict[str, int] = {}
        self._sum_request = (SAdsSumRequest * 2)()
        self._generation = 0
        # the outage in progress: when its first request failed
        self._lost_at: float | None = None

    @property
    def connected(self) -> bool:
        return self._conn is not None

    @property
    def usable(self) -> bool:
        """Connected, and neither dead nor ended by a fatal error."""
        return self._conn is not None and self.fatal is None and self.dead is None

    def connect(self) -> CableRefStatus:
        """Connect, acquire handles, read the status (one attempt bounded by ``timeout_s``)."""
        timeout_s = self.settings.timeout_s
        deadline = time.monotonic() + timeout_s
        last: BaseException | None = None
        with ADS_LOCK:
            while True:
                try:
                    return self._establish()
                except LINK_ERRORS as exc:
                    last = exc
                    self.drop()
                except BaseException:
                    self.drop()  # refused (version, sizes): close the connection now
                    raise
                if time.monotonic() + 0.05 > deadline:
                    raise AdsPlcError(
                        f"connecting to the PLC at {self.address}",
                        f"unreachable within {timeout_s:g} s ({last})",
                        ads_code(last),
                    ) from last
                time.sleep(0.05)

    def close(self) -> None:
        """Release the handles (while the link lives) and disconnect."""
        with ADS_LOCK:
            if self._conn is not None and self.dead is None:
                for h in self._handles.values():
                    try:
                        self._conn.release_handle(h)
                    except LINK_ERRORS:
                        pass
            self.drop()

    def drop(self) -> None:
        """Close the connection, whatever state it is in."""
        if self._conn is not None:
            try:
                self._conn.close()
            except LINK_ERRORS:
                pass
        self._conn = None
        self._handles = {}

    def _establish(self) -> CableRefStatus:
        """Open the connection, get handles and symbol info, return the status (sum read)."""
        s = self.settings
        conn = pyads.Connection(s.ams_net_id, s.ams_port, s.ip)
        conn.open()
        self._conn = conn
        conn.set_timeout(max(int(s.ads_timeout_s * 1000), 1))
        self._check_version(conn)
        handles = {
            name: int(conn.get_handle(name)) for name in (SYM_COMMAND, SYM_STATUS, SYM_PC_HEARTBEAT)
        }
        sums = (SAdsSumRequest * 2)()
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
            if ads_code(exc) != ADSERR_DEVICE_SYMBOLNOTFOUND:
                raise  # a link failure: retried by the caller
            raise AdsPlcError(
                action,
                f"the PLC has no {SYM_INTERFACE_VERSION} (an interface older than version 2); "
                f"this cableref speaks interface version {INTERFACE_VERSION}",
                ads_code(exc),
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

    def dead_error(self, action: str) -> AdsPlcError:
        assert self.dead is not None
        detail, code = self.dead
        return AdsPlcError(action, detail, code)

    def _reconnect(self, action: str, cause: BaseException) -> None:
        """The recipe: close, open, re-acquire handles; fail for good if the PLC restarted.

        The window is counted from the outage's first failure, whichever thread met it: the
        heartbeat thread and the caller do not take a window each (that reported a dead PLC
        after twice the window), and once it has passed the link is dead for this controller."""
        if self.dead is not None:
            raise self.dead_error(action) from cause
        if self._lost_at is None:
            self._lost_at = time.monotonic()
        window = self.settings.reconnect_window_s
        deadline = self._lost_at + window
        last: BaseException = cause
        while True:
            self.drop()
            try:
                st = self._establish()
                break
            except LINK_ERRORS as exc:
                last = exc
            if time.monotonic() + 0.05 > deadline:
                self.drop()
                self.dead = (
                    f"link to the PLC at {self.address} lost and not back within "
                    f"{window:g} s ({last})",
                    ads_code(last),
                )
                raise self.dead_error(action) from last
            time.sleep(0.05)
        self._lost_at = None
        self.reconnects += 1
        if st.boot_id != self.boot_id:
            self.fatal = AdsPlcError(
                action,
                f"the PLC at {self.address} restarted (boot id {self.boot_id} -> {st.boot_id}): "
                "its motion state is lost and the move is not sent again; reconnect with a new "
                "AdsController",
            )
            raise self.fatal
        if self.after_reconnect is not None:
            self.fatal = self.after_reconnect(st, action)
            if self.fatal is not None:
                raise self.fatal

    def io(self, action: str, fn: Callable[[pyads.Connection], T]) -> T:
        """One ADS request, with the reconnect recipe and one retry on a link failure."""
        if self.fatal is not None:
            raise self.fatal
        if self.dead is not None:
            raise self.dead_error(action)
        with ADS_LOCK:
            gen = self._generation
            try:
                if self._conn is None:
                    raise ADSError(ADSERR_CLIENT_SYNCTIMEOUT, "not connected")
                return fn(self._conn)
            except LINK_ERRORS as exc:
                if self._generation == gen or self._conn is None:
                    self._reconnect(action, exc)
                elif self.dead is not None:
                    raise self.dead_error(action) from exc
            assert self._conn is not None
            try:
                return fn(self._conn)
            except LINK_ERRORS as exc:
                raise AdsPlcError(action, f"{exc}", ads_code(exc)) from exc

    def write(
        self, action: str, symbol: str, value: ctypes.Structure | ctypes.Array[ctypes.c_ubyte]
    ) -> None:
        """Write ``value`` (a ctypes object) to ``symbol`` by handle, in one request."""
        self.io(
            action,
            lambda c: c.write(
                ads_const.ADSIGRP_SYM_VALBYHND, self._handles[symbol], value, type(value)
            ),
        )

    def status(self) -> CableRefStatus:
        """Read the PLC status (one request by handle); a changed boot id is fatal."""
        st = self.io(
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
        return st

    def snapshot(self) -> tuple[CableRefStatus, CableRefCommand]:
        """Status and command mailbox in one sum read."""
        st, cmd = self.io("reading status and mailbox", self._snapshot_raw)
        self._check_boot(st, "reading status and mailbox")
        return st, cmd

    def _check_boot(self, st: CableRefStatus, action: str) -> None:
        if self.boot_id is not None and st.boot_id != self.boot_id:
            self.fatal = AdsPlcError(
                action, f"the PLC at {self.address} restarted (boot id changed); move state lost"
            )
            raise self.fatal
