"""The PLC runtime's ADS device (AMS port 851 on TwinCAT): what each ADS command does on the
simulated PLC's memory. Every request runs under the PLC's lock, so it falls between two cycles
as on TwinCAT (a sum request is one consistent snapshot).

Served: device info (24 bytes), state and control (STOP stops the cycle, RUN resumes), reads and
writes by index group 0x4040 / offset and by handle (lengths checked), handles by name
(case-insensitive, structure members, array elements) and their release, symbol information and
the symbol / data-type upload, sum read / write / read-write (and READEX, READEX2, add and
delete notifications in one request), and device notifications (cyclic, on change) with their
deletion. See ``plc/README.md`` for the table."""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from cableref.plc.ams import protocol as p
from cableref.plc.ams.symbols import Place, SymbolTable, symbol_entry

#: What ReadDeviceInfo answers: TwinCAT 3.1.4024's PLC runtime.
DEVICE_NAME = b"Plc30 App"
DEVICE_VERSION = (3, 1, 4024)
_FIRST_HANDLE = 0x3A000001
_FIRST_NOTIFICATION = 0x2A001
#: 100 ns units of a notification's cycle time; seconds since 1601 of the FILETIME time stamps.
_TICKS_PER_S = 10_000_000
_FILETIME_EPOCH_S = 11_644_473_600
_U32 = struct.Struct("<I")
_U32x2 = struct.Struct("<II")
_U32x3 = struct.Struct("<III")
_U32x4 = struct.Struct("<IIII")
_ADDNOTE = struct.Struct("<IIIIII16x")


class Peer(Protocol):
    """A client connection notifications go to."""

    closed: bool

    def send(self, data: bytes) -> None: ...


@dataclass
class _Notification:
    peer: Peer
    client: tuple[bytes, int]  # the client's AMS address (the add request's source)
    server: tuple[bytes, int]
    offset: int
    length: int
    on_change: bool
    period_cycles: int
    due: int
    last: bytes | None = None


def _u32s(data: bytes, n: int, at: int = 0) -> tuple[int, ...]:
    if len(data) < at + 4 * n:
        raise p.AdsFault(p.ERR_INVALID_SIZE)
    return struct.unpack_from(f"<{n}I", data, at)


class AdsDevice:
    """The ADS device of the simulated PLC over ``symbols`` (memory guarded by ``lock``).

    ``cycle()`` gives the PLC's cycle count (the clock of notifications). ``running`` is the
    state WriteControl sets (the PLC's loop runs cycles only while it is true); ``faulted``
    (set by the PLC) reads as STOP too."""

    def __init__(
        self, symbols: SymbolTable, lock: threading.RLock, cycle: Callable[[], int]
    ) -> None:
        self.symbols = symbols
        self.lock = lock
        self.cycle = cycle
        self.running = True
        self.faulted = False
        #: requests waiting for the lock: the PLC's loop lets them in before its next cycle
        self.waiting = 0
        self._waiting_lock = threading.Lock()
        self._handles: dict[int, Place] = {}
        self._next_handle = _FIRST_HANDLE
        self._notes: dict[int, _Notification] = {}
        self._next_note = _FIRST_NOTIFICATION

    @property
    def ads_state(self) -> int:
        return p.ADSSTATE_RUN if self.running and not self.faulted else p.ADSSTATE_STOP

    @property
    def handles(self) -> int:
        return len(self._handles)

    @property
    def notifications(self) -> int:
        return len(self._notes)

    # --- one request
    def request(self, peer: Peer, head: p.AmsHeader, data: bytes) -> bytes:
        """The response data of one ADS request (its return code first)."""
        with self._waiting_lock:
            self.waiting += 1
        try:
            self.lock.acquire()
        finally:
            with self._waiting_lock:
                self.waiting -= 1
        try:
            try:
                return self._dispatch(peer, head, data)
            except p.AdsFault as exc:
                return _failure(head.command, exc.code)
            except (struct.error, ValueError, IndexError):
                return _failure(head.command, p.ERR_INVALID_SIZE)
            except Exception:  # noqa: BLE001 - a device answers, whatever went wrong
                return _failure(head.command, p.ERR_DEVICE_ERROR)
        finally:
            self.lock.release()

    def _dispatch(self, peer: Peer, head: p.AmsHeader, data: bytes) -> bytes:
        cmd = head.command
        if cmd == p.CMD_READ_DEVICE_INFO:
            major, minor, build = DEVICE_VERSION
            return struct.pack("<IBBH16s", 0, major, minor, build, DEVICE_NAME)
        if cmd == p.CMD_READ_STATE:
            return struct.pack("<IHH", 0, self.ads_state, 0)
        if cmd == p.CMD_WRITE_CONTROL:
            state, _dev, _n = struct.unpack_from("<HHI", data)
            self._control(state)
            return _U32.pack(0)
        if cmd == p.CMD_READ:
            group, offset, length = _u32s(data, 3)
            out = self.read(group, offset, length)
            return _U32x2.pack(0, len(out)) + out
        if cmd == p.CMD_WRITE:
            group, offset, length = _u32s(data, 3)
            if len(data) < 12 + length:
                raise p.AdsFault(p.ERR_INVALID_SIZE)
            self.write(group, offset, data[12 : 12 + length])
            return _U32.pack(0)
        if cmd == p.CMD_READ_WRITE:
            group, offset, rlen, wlen = _u32s(data, 4)
            if len(data) < 16 + wlen:
                raise p.AdsFault(p.ERR_INVALID_SIZE)
            out = self.read_write(peer, head, group, offset, rlen, data[16 : 16 + wlen])
            return _U32x2.pack(0, len(out)) + out
        if cmd == p.CMD_ADD_NOTIFICATION:
            return _U32x2.pack(0, self.add_notification(peer, head, data[:40]))
        if cmd == p.CMD_DEL_NOTIFICATION:
            self.delete_notification(_u32s(data, 1)[0])
            return _U32.pack(0)
        raise p.AdsFault(p.ERR_SRV_NOT_SUPP)

    def _control(self, state: int) -> None:
        if state == p.ADSSTATE_RUN:
            self.running = True
        elif state == p.ADSSTATE_STOP:
            self.running = False
        else:
            raise p.AdsFault(p.ERR_INVALID_PARM)

    # --- read, write, read-write
    def _by_handle(self, handle: int) -> Place:
        place = self._handles.get(handle)
        if place is None:
            raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)
        return place

    def read(self, group: int, offset: int, length: int) -> bytes:
        if group == p.IG_PLC_DATA:
            return self.symbols.read(offset, length)
        if group == p.IG_SYM_VALBYHND:
            place = self._by_handle(offset)
            if length > place.size:
                raise p.AdsFault(p.ERR_INVALID_SIZE)
            return self.symbols.read(place.offset, length)
        info = {
            p.IG_SYM_UPLOADINFO2: self.symbols.upload_info,
            p.IG_SYM_UPLOADINFO: self.symbols.upload_info[:8],
            p.IG_SYM_UPLOAD: self.symbols.symbol_upload,
            p.IG_SYM_DT_UPLOAD: self.symbols.datatype_upload,
            p.IG_SYM_VERSION: b"\x01",
        }.get(group)
        if info is None:
            raise p.AdsFault(p.ERR_INVALID_GRP)
        return info[:length]

    def write(self, group: int, offset: int, data: bytes) -> None:
        if group == p.IG_PLC_DATA:
            self.symbols.write(offset, data)
        elif group == p.IG_SYM_VALBYHND:
            place = self._by_handle(offset)
            if len(data) > place.size:
                raise p.AdsFault(p.ERR_INVALID_SIZE)
            self.symbols.write(place.offset, data)
        elif group == p.IG_SYM_RELEASEHND:
            if len(data) != 4:
                raise p.AdsFault(p.ERR_INVALID_SIZE)
            if self._handles.pop(_U32.unpack(data)[0], None) is None:
                raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)
        else:
            raise p.AdsFault(p.ERR_INVALID_GRP)

    def read_write(
        self, peer: Peer, head: p.AmsHeader, group: int, offset: int, rlen: int, wdata: bytes
    ) -> bytes:
        if group in _SUMS:
            return _SUMS[group](self, peer, head, offset, rlen, wdata)
        if group in (p.IG_SYM_HNDBYNAME, p.IG_SYM_VALBYNAME, p.IG_SYM_INFOBYNAME):
            place = self.symbols.resolve(wdata.decode("cp1252", "replace"))
            if group == p.IG_SYM_HNDBYNAME:
                if rlen < 4:
                    raise p.AdsFault(p.ERR_INVALID_SIZE)
                handle = self._next_handle
                self._next_handle += 1
                self._handles[handle] = place
                return _U32.pack(handle)
            if group == p.IG_SYM_VALBYNAME:
                if rlen > place.size:
                    raise p.AdsFault(p.ERR_INVALID_SIZE)
                return self.symbols.read(place.offset, rlen)
            return _U32x3.pack(p.IG_PLC_DATA, place.offset, place.size)[:rlen]
        if group == p.IG_SYM_INFOBYNAMEEX:
            entry = symbol_entry(self.symbols.resolve(wdata.decode("cp1252", "replace")))
            if rlen < len(entry):
                raise p.AdsFault(p.ERR_INVALID_SIZE)
            return entry
        raise p.AdsFault(p.ERR_INVALID_GRP)

    # --- sum requests: n sub-requests in one, each with its own return code
    @staticmethod
    def _one(fn: Callable[..., bytes | None], *args: Any) -> tuple[int, bytes]:
        """One sub-request: its return code and data."""
        try:
            return 0, fn(*args) or b""
        except p.AdsFault as exc:
            return exc.code, b""

    def _sum_read(self, _peer: Peer, _h: p.AmsHeader, n: int, rlen: int, w: bytes) -> bytes:
        return self._sum_reads(n, rlen, w, ex=0)

    def _sum_readex(self, _peer: Peer, _h: p.AmsHeader, n: int, rlen: int, w: bytes) -> bytes:
        return self._sum_reads(n, rlen, w, ex=1)

    def _sum_readex2(self, _peer: Peer, _h: p.AmsHeader, n: int, rlen: int, w: bytes) -> bytes:
        return self._sum_reads(n, rlen, w, ex=2)

    def _sum_reads(self, n: int, rlen: int, w: bytes, ex: int) -> bytes:
        """0xF080 (codes, then each read padded to its length), 0xF083 (code and length each)
        and 0xF084 (code and length each, the data packed)."""
        if len(w) != 12 * n:
            raise p.AdsFault(p.ERR_INVALID_SIZE)
        heads, datas = [], []
        for k in range(n):
            group, offset, length = _U32x3.unpack_from(w, 12 * k)
            if group in _SUMS:
                code, out = p.ERR_INVALID_GRP, b""
            else:
                code, out = self._one(self.read, group, offset, length)
            heads.append(_U32.pack(code) if ex == 0 else _U32x2.pack(code, len(out)))
            datas.append(out if ex == 2 else out + bytes(length - len(out)))
        reply = b"".join(heads) + b"".join(datas)
        if len(reply) > rlen:
            raise p.AdsFault(p.ERR_INVALID_SIZE)
        return reply

    def _sum_write(self, _peer: Peer, _h: p.AmsHeader, n: int, rlen: int, w: bytes) -> bytes:
        heads = [_U32x3.unpack_from(w, 12 * k) for k in range(n)]
        at = 12 * n
        if len(w) != at + sum(h[2] for h in heads):
            raise p.AdsFault(p.ERR_INVALID_SIZE)
        codes = []
        for group, offset, length in heads:
            chunk = w[at : at + length]
            at += length
            if group in _SUMS:
                codes.append(p.ERR_INVALID_GRP)
                continue
            code, _ = self._one(self.write, group, offset, chunk)
            codes.append(code)
        return b"".join(_U32.pack(c) for c in codes)

    def _sum_read_write(self, peer: Peer, head: p.AmsHeader, n: int, rlen: int, w: bytes) -> bytes:
        heads = [_U32x4.unpack_from(w, 16 * k) for k in range(n)]
        at = 16 * n
        if len(w) != at + sum(h[3] for h in heads):
            raise p.AdsFault(p.ERR_INVALID_SIZE)
        results, datas = [], []
        for group, offset, sub_rlen, wlen in heads:
            chunk = w[at : at + wlen]
            at += wlen
            if group in _SUMS:
                code, out = p.ERR_INVALID_GRP, b""
            else:
                code, out = self._one(self.read_write, peer, head, group, offset, sub_rlen, chunk)
            results.append(_U32x2.pack(code, len(out)))
            datas.append(out)
        return b"".join(results) + b"".join(datas)

    def _sum_add_notes(self, peer: Peer, head: p.AmsHeader, n: int, rlen: int, w: bytes) -> bytes:
        if len(w) != 40 * n:
            raise p.AdsFault(p.ERR_INVALID_SIZE)
        out = []
        for k in range(n):
            try:
                out.append(
                    _U32x2.pack(0, self.add_notification(peer, head, w[40 * k : 40 * k + 40]))
                )
            except p.AdsFault as exc:
                out.append(_U32x2.pack(exc.code, 0))
        return b"".join(out)

    def _sum_del_notes(self, _peer: Peer, _h: p.AmsHeader, n: int, rlen: int, w: bytes) -> bytes:
        codes = []
        for handle in _u32s(w, n):
            code, _ = self._one(self.delete_notification, handle)
            codes.append(code)
        return b"".join(_U32.pack(c) for c in codes)

    # --- device notifications
    def add_notification(self, peer: Peer, head: p.AmsHeader, data: bytes) -> int:
        group, offset, length, mode, _max_delay, cycle_ticks = _ADDNOTE.unpack(data)
        if mode not in (
            p.TRANS_SERVERCYCLE,
            p.TRANS_SERVERONCHA,
            p.TRANS_SERVERCYCLE2,
            p.TRANS_SERVERONCHA2,
        ):
            raise p.AdsFault(p.ERR_TRANSMODE_NOT_SUPP)
        if group == p.IG_SYM_VALBYHND:
            place = self._by_handle(offset)
            if length > place.size:
                raise p.AdsFault(p.ERR_INVALID_SIZE)
            at = place.offset
        elif group == p.IG_PLC_DATA:
            self.symbols.read(offset, length)  # the range exists
            at = offset
        else:
            raise p.AdsFault(p.ERR_INVALID_GRP)
        period = max(round(cycle_ticks / _TICKS_PER_S / 0.001), 1)
        handle = self._next_note
        self._next_note += 1
        self._notes[handle] = _Notification(
            peer,
            (head.source_net_id, head.source_port),
            (head.target_net_id, head.target_port),
            at,
            length,
            mode in (p.TRANS_SERVERONCHA, p.TRANS_SERVERONCHA2),
            period,
            self.cycle(),
        )
        return handle

    def delete_notification(self, handle: int) -> None:
        if self._notes.pop(handle, None) is None:
            raise p.AdsFault(p.ERR_NOTIFY_HANDLE_INVALID)

    def drop_peer(self, peer: Peer) -> None:
        """Forget the notifications of a closed connection."""
        with self.lock:
            for h in [h for h, n in self._notes.items() if n.peer is peer]:
                del self._notes[h]

    def due_notifications(self) -> list[tuple[Peer, bytes]]:
        """The notification frames due now (the caller holds the lock; send them after)."""
        if not self._notes:
            return []
        now = self.cycle()
        stamp = struct.pack("<Q", int((time.time() + _FILETIME_EPOCH_S) * _TICKS_PER_S))
        out = []
        for handle, note in list(self._notes.items()):
            if note.peer.closed:
                del self._notes[handle]
                continue
            if now < note.due:
                continue
            note.due = now + note.period_cycles
            data = self.symbols.read(note.offset, note.length)
            if note.on_change and data == note.last:
                continue
            note.last = data
            sample = _U32x2.pack(handle, len(data)) + data
            body = _U32.pack(1) + stamp + _U32.pack(1) + sample
            msg = _U32.pack(len(body)) + body
            frame = p.frame(note.client, note.server, p.CMD_NOTIFICATION, p.SF_REQUEST, 0, msg)
            out.append((note.peer, frame))
        return out


def _failure(command: int, code: int) -> bytes:
    """The response data of a refused request: its code, and a zero length where the
    response carries one."""
    if command in (p.CMD_READ, p.CMD_READ_WRITE, p.CMD_ADD_NOTIFICATION):
        return _U32x2.pack(code, 0)
    return _U32.pack(code)


_SumFn = Callable[[AdsDevice, Peer, p.AmsHeader, int, int, bytes], bytes]
_SUMS: dict[int, _SumFn] = {
    p.IG_SUMUP_READ: AdsDevice._sum_read,
    p.IG_SUMUP_WRITE: AdsDevice._sum_write,
    p.IG_SUMUP_READWRITE: AdsDevice._sum_read_write,
    p.IG_SUMUP_READEX: AdsDevice._sum_readex,
    p.IG_SUMUP_READEX2: AdsDevice._sum_readex2,
    p.IG_SUMUP_ADDDEVNOTE: AdsDevice._sum_add_notes,
    p.IG_SUMUP_DELDEVNOTE: AdsDevice._sum_del_notes,
}

__all__ = ["DEVICE_NAME", "DEVICE_VERSION", "AdsDevice", "Peer"]
