"""What the simulated PLC serves over AMS/TCP (cableref.plc.ams), as TwinCAT 3.1 serves it: the
symbol table against the PC's mirror of the interface (no network), then pyads, the PC's own
client, against the server (port 48898, the ads lane). ``test_plc_adsprobe.py`` checks the same
with a client that is not pyads."""

from __future__ import annotations

import ctypes
import struct
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pyads
import pytest
from pyads import constants as c

import cableref as cr
from cableref.plc import SimulatedPlc
from cableref.plc.ams import AdsFault
from cableref.plc.ams.protocol import AmsHeader
from cableref.plc.interface import (
    INTERFACE_VERSION,
    SYM_STATUS,
    CableRefCommand,
    CableRefHeartbeat,
    CableRefStatus,
)

GVL = "GVL_CableRef"
CableRefNames = ("stCommand", "stStatus", "stPcHeartbeat", "nInterfaceVersion")


@pytest.fixture(scope="module")
def plc(ipanema: cr.Robot) -> SimulatedPlc:
    return SimulatedPlc(ipanema, heartbeat_timeout_s=60.0)


def _decode_types(blob: bytes) -> dict[str, dict[str, Any]]:
    """The data-type upload decoded as a client does: name -> size and members' offsets."""
    out: dict[str, dict[str, Any]] = {}

    def entry(raw: bytes) -> tuple[str, str, int, int, int, int, int]:
        _v, _i, _p, _r, size, offs, adst, flags, ln, lt, lc, dims, subs = struct.unpack_from(
            "<IHHIIIIIHHHHH", raw, 4
        )
        name = raw[42 : 42 + ln].decode()
        tname = raw[43 + ln : 43 + ln + lt].decode()
        return name, tname, size, offs, dims, subs, 42 + ln + lt + lc + 3 + 8 * dims

    at = 0
    while at < len(blob):
        (n,) = struct.unpack_from("<I", blob, at)
        raw = blob[at : at + n]
        name, _t, size, _o, _d, subs, k = entry(raw)
        members = {}
        for _ in range(subs):
            (m,) = struct.unpack_from("<I", raw, k)
            mname, mtype, msize, moffs, *_ = entry(raw[k : k + m])
            members[mname] = (moffs, msize, mtype)
            k += m
        out[name] = {"size": size, "members": members}
        at += n
    return out


@pytest.mark.parametrize("struct_t", [CableRefCommand, CableRefStatus, CableRefHeartbeat])
def test_the_data_type_upload_agrees_with_the_pc_mirror(
    plc: SimulatedPlc, struct_t: type[ctypes.Structure]
) -> None:
    types = _decode_types(plc.symbols.datatype_upload)
    name = {CableRefCommand: "ST_CableRefCommand", CableRefStatus: "ST_CableRefStatus"}.get(
        struct_t, "ST_CableRefHeartbeat"
    )
    t = types[name]
    assert t["size"] == ctypes.sizeof(struct_t)
    for fname, ftype in struct_t._fields_:  # the PC's names are the PLC's
        offs, size, _ = t["members"][fname]
        assert (offs, size) == (getattr(struct_t, fname).offset, ctypes.sizeof(ftype)), fname
    assert list(t["members"]) == [f for f, _ in struct_t._fields_]  # in declaration order


def test_names_resolve_case_insensitively_to_members_and_elements(plc: SimulatedPlc) -> None:
    status = plc.symbols.resolve(SYM_STATUS)
    hb = plc.symbols.resolve("gvl_cableref.STSTATUS.heartbeat")
    assert hb.name == f"{SYM_STATUS}.heartbeat" and hb.type.name == "UDINT"
    assert hb.offset == status.offset + CableRefStatus.heartbeat.offset
    el = plc.symbols.resolve(f"{SYM_STATUS}.lengths_cmd[3]")
    assert el.offset == status.offset + CableRefStatus.lengths_cmd.offset + 3 * 8
    assert el.type.name == "LREAL"
    enum = plc.symbols.resolve(f"{SYM_STATUS}.state")
    assert enum.type.name == "E_CableRefState" and enum.size == 2
    for bad in (
        f"{SYM_STATUS}.nope",
        f"{SYM_STATUS}.lengths_cmd[12]",  # ARRAY [0..11]
        f"{SYM_STATUS}.heartbeat[0]",
        "GVL_CableRef",
        "MAIN.x",
    ):
        with pytest.raises(AdsFault) as exc:
            plc.symbols.resolve(bad)
        assert exc.value.code == 0x710, bad


# --- pyads against the server -------------------------------------------------------------
@pytest.fixture(scope="module")
def served(ipanema: cr.Robot) -> Iterator[SimulatedPlc]:
    with SimulatedPlc(ipanema, heartbeat_timeout_s=60.0) as plc:
        yield plc


@pytest.fixture(scope="module")
def conn(served: SimulatedPlc) -> Iterator[pyads.Connection]:
    a = served.address
    with pyads.Connection(a["ams_net_id"], a["ams_port"], a["ip_address"]) as connection:
        yield connection


def _code(exc: pytest.ExceptionInfo[pyads.ADSError]) -> int:
    return int(exc.value.err_code)


@pytest.mark.ads
def test_router_answers_an_unknown_net_id_and_port(served: SimulatedPlc) -> None:
    for net_id, port, code in (("127.0.0.2.1.1", 851, 0x7), ("127.0.0.1.1.1", 852, 0x6)):
        with pyads.Connection(net_id, port, "127.0.0.1") as other:
            with pytest.raises(pyads.ADSError) as exc:
                other.read_state()
            assert _code(exc) == code, (net_id, port)


@pytest.mark.ads
def test_device_info_state_and_upload(conn: pyads.Connection) -> None:
    name, version = conn.read_device_info()
    assert name == "Plc30 App" and (version.version, version.revision, version.build) == (
        3,
        1,
        4024,
    )
    assert conn.read_state() == (c.ADSSTATE_RUN, 0)
    symbols = {s.name: s for s in conn.get_all_symbols()}  # 0xF00F then 0xF00B
    assert set(symbols) == {f"{GVL}.{n}" for n in CableRefNames}
    st = symbols[SYM_STATUS]
    assert (st.index_group, st.symbol_type) == (0x4040, "ST_CableRefStatus")
    version_sym = symbols[f"{GVL}.nInterfaceVersion"]
    assert version_sym.plc_type is pyads.PLCTYPE_UDINT
    assert version_sym.read() == INTERFACE_VERSION
    info = conn.read(0xF00F, 0, ctypes.c_ubyte * 24, return_ctypes=True)  # 24 of 64 bytes
    n_symbols, sym_bytes = struct.unpack_from("<II", bytes(info))
    assert n_symbols == 4 and sym_bytes > 0


@pytest.mark.ads
def test_members_by_name_and_lengths_checked(conn: pyads.Connection) -> None:
    name = "gvl_cableref.ststatus.Heartbeat"
    a = conn.read_by_name(name, pyads.PLCTYPE_UDINT)
    time.sleep(0.02)
    assert conn.read_by_name(name, pyads.PLCTYPE_UDINT) > a
    h = conn.get_handle(name)
    try:
        with pytest.raises(pyads.ADSError) as exc:
            conn.read(c.ADSIGRP_SYM_VALBYHND, h, pyads.PLCTYPE_LREAL)  # 8 bytes of a UDINT
        assert _code(exc) == 0x705
    finally:
        conn.release_handle(h)
    with pytest.raises(pyads.ADSError) as exc:
        conn.read(c.ADSIGRP_SYM_VALBYHND, h, pyads.PLCTYPE_UDINT)  # released
    assert _code(exc) == 0x710
    with pytest.raises(pyads.ADSError) as exc:
        conn.read(0x4040, 10**6, pyads.PLCTYPE_UDINT)
    assert _code(exc) == 0x703
    with pytest.raises(pyads.ADSError) as exc:
        conn.read(0x4321, 0, pyads.PLCTYPE_UDINT)
    assert _code(exc) == 0x702
    # a sum read (0xF080 by index group / offset) of members: one snapshot of one cycle
    values = conn.read_list_by_name([f"{SYM_STATUS}.heartbeat", f"{SYM_STATUS}.state"])
    assert values[f"{SYM_STATUS}.state"] == 0 and values[f"{SYM_STATUS}.heartbeat"] > a


@pytest.mark.ads
def test_notifications_cyclic_and_deleted(conn: pyads.Connection) -> None:
    got: list[int] = []
    lock = threading.Lock()

    def on_note(_handle: int, _name: str, _ts: Any, value: Any) -> None:
        with lock:
            got.append(int(value))

    cb = conn.notification(pyads.PLCTYPE_UDINT)(on_note)
    attr = pyads.NotificationAttrib(4, trans_mode=c.ADSTRANS_SERVERCYCLE, cycle_time=10)
    handles = conn.add_device_notification(f"{SYM_STATUS}.heartbeat", attr, cb)
    time.sleep(0.3)
    conn.del_device_notification(*handles)
    time.sleep(0.05)
    with lock:
        seen = list(got)
    time.sleep(0.1)
    assert len(got) == len(seen)  # deleted: nothing more comes
    assert len(seen) >= 5 and np.all(np.diff(seen) > 0)


@pytest.mark.ads
def test_stop_stops_the_cycle_and_commands_wait_for_run(
    served: SimulatedPlc, conn: pyads.Connection
) -> None:
    conn.write_control(c.ADSSTATE_STOP, 0, 0, pyads.PLCTYPE_INT)
    try:
        assert conn.read_state()[0] == c.ADSSTATE_STOP and not served.running
        st0 = served.status()
        cmd = CableRefCommand(head=st0.seq_ack + 1, tail=st0.seq_ack + 1, command=5, client_id=7)
        cmd.n_cables = st0.n_cables
        conn.write_by_name(f"{GVL}.stCommand", cmd, type(cmd))
        time.sleep(0.05)
        st1 = served.status()
        assert (st1.heartbeat, st1.seq_ack) == (st0.heartbeat, st0.seq_ack)  # nothing ran
    finally:
        conn.write_control(c.ADSSTATE_RUN, 0, 0, pyads.PLCTYPE_INT)
    deadline = time.monotonic() + 2.0
    while served.status().seq_ack == st0.seq_ack and time.monotonic() < deadline:
        time.sleep(0.005)
    st2 = served.status()
    assert conn.read_state()[0] == c.ADSSTATE_RUN
    assert st2.seq_ack == st0.seq_ack + 1 and st2.owner_id == 7  # latched once it ran again
    assert st2.heartbeat > st1.heartbeat


# --- the device's sum commands, request by request (no network) ----------------------------
class _Peer:
    closed = False

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.sent.append(data)


def _rw(plc: SimulatedPlc, group: int, offset: int, rlen: int, wdata: bytes) -> bytes:
    head = AmsHeader(bytes(6), 851, bytes(6), 40000, 9, 4, 16 + len(wdata), 0, 1)
    body = struct.pack("<IIII", group, offset, rlen, len(wdata)) + wdata
    return plc.ads.request(_Peer(), head, body)


def test_sum_write_read_write_and_readex2(plc: SimulatedPlc) -> None:
    hb = plc.symbols.resolve(f"{GVL}.stPcHeartbeat")
    # 0xF082: two handles by name in one request, one name unknown
    names = [b"gvl_cableref.stpcheartbeat.COUNT", b"GVL_CableRef.nope"]
    heads = b"".join(struct.pack("<IIII", 0xF003, 0, 4, len(n)) for n in names)
    out = _rw(plc, 0xF082, 2, 64, heads + b"".join(names))
    code, length = struct.unpack_from("<II", out)
    assert (code, length) == (0, 2 * 8 + 4)  # (code, length) each, then one handle
    codes = struct.unpack_from("<IIII", out, 8)
    assert (codes[0], codes[1], codes[2], codes[3]) == (0, 4, 0x710, 0)
    (handle,) = struct.unpack_from("<I", out, 24)
    # 0xF081: the member by handle, then 9 bytes at the GVL's last variable (past its end)
    last = plc.symbols.resolve(f"{GVL}.nInterfaceVersion").offset
    subs = struct.pack("<III", 0xF005, handle, 4) + struct.pack("<III", 0x4040, last, 9)
    out = _rw(plc, 0xF081, 2, 8, subs + struct.pack("<I", 77) + bytes(9))
    assert struct.unpack_from("<IIII", out) == (0, 8, 0, 0x705)
    assert CableRefHeartbeat.from_buffer_copy(plc.symbols.read(hb.offset, 8)).count == 77
    assert plc.symbols.read(last, 4) == struct.pack("<I", INTERFACE_VERSION)  # not written
    # 0xF084: code and length each, the data packed; a released handle 0x710
    assert _rw(plc, 0xF006, 0, 0, b"") != b""  # (a read-write of 0xF006 is refused)
    subs = struct.pack("<III", 0xF005, handle, 4) + struct.pack("<III", 0x4040, 10**6, 4)
    out = _rw(plc, 0xF084, 2, 64, subs)
    _code, _len, c0, n0, c1, n1, value = struct.unpack_from("<IIIIIII", out)
    assert (c0, n0, c1, n1, value) == (0, 4, 0x703, 0, 77)


def test_control_and_unknown_commands(plc: SimulatedPlc) -> None:
    def call(command: int, data: bytes) -> bytes:
        head = AmsHeader(bytes(6), 851, bytes(6), 40000, command, 4, len(data), 0, 1)
        return plc.ads.request(_Peer(), head, data)

    assert call(5, struct.pack("<HHI", 2, 0, 0)) == struct.pack("<I", 0x70B)  # RESET: refused
    assert plc.running
    assert call(5, struct.pack("<HHI", 6, 0, 0)) == struct.pack("<I", 0)
    try:
        assert call(4, b"") == struct.pack("<IHH", 0, 6, 0)  # STOP
    finally:
        call(5, struct.pack("<HHI", 5, 0, 0))
    assert call(4, b"") == struct.pack("<IHH", 0, 5, 0)
    assert call(42, b"") == struct.pack("<I", 0x701)
    assert call(2, b"\x01") == struct.pack("<II", 0x705, 0)  # a read without its header
    # an add-notification by 0x4040 (on change), then deleted twice
    st = plc.symbols.resolve(f"{SYM_STATUS}.state")
    add = struct.pack("<IIIIII16x", 0x4040, st.offset, 2, 4, 0, 10_000)
    code, handle = struct.unpack("<II", call(6, add))
    assert code == 0 and plc.ads.notifications == 1
    assert call(7, struct.pack("<I", handle)) == struct.pack("<I", 0)
    assert call(7, struct.pack("<I", handle)) == struct.pack("<I", 0x714)
    bad_mode = struct.pack("<IIIIII16x", 0x4040, st.offset, 2, 1, 0, 10_000)
    assert struct.unpack("<II", call(6, bad_mode))[0] == 0x713
