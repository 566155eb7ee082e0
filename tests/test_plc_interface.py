"""The TwinCAT declarations (parsed by blark) agree with the mirror cableref.plc.interface.

The structures are compared through blark's syntax tree and the ctypes layout built from it (the
layout the simulated PLC serves), never through regular expressions over the text: a declaration
TwinCAT would read differently (another type, bound, order, a missing pack_mode) cannot pass.
"""

from __future__ import annotations

import ctypes
import hashlib
import json

import pytest

from cableref.plc import interface as itf
from cableref.plc.project import default_project
from cableref.plc.st import ArrayT, EnumT, Sources, StructT, load_sources, type_name

#: INTERFACE_VERSION -> fingerprint of every interface declaration. A change of a declaration
#: without a new version fails here: bump GVL_CableRefParams.INTERFACE_VERSION and the mirror's,
#: and add the new fingerprint (printed by the failure).
FINGERPRINTS = {2: "c077ef29fd017051", 3: "4f1b58760978545c", 4: "dae1a35172f7136e"}


@pytest.fixture(scope="module")
def src() -> Sources:
    # the parse is cached per file (plc/st/parse_cache.py): not a second parse of the project
    return load_sources(default_project())


def _elementary(t: object) -> tuple[str, int]:
    """(elementary type name, element count) of a field type; enums by their base type."""
    count = 1
    if isinstance(t, ArrayT):
        for lo, hi in t.dims:
            count *= hi - lo + 1
        t = t.elem
    if isinstance(t, EnumT):
        return t.name, count
    assert isinstance(t, str), t
    return t, count


def _ctype_of(field_type: object) -> tuple[type, int]:
    if hasattr(field_type, "_length_"):
        return field_type._type_, field_type._length_  # type: ignore[attr-defined]
    return field_type, 1  # type: ignore[return-value]


@pytest.mark.parametrize(
    ("st_name", "py"),
    [
        ("ST_CableRefCommand", itf.CableRefCommand),
        ("ST_CableRefStatus", itf.CableRefStatus),
        ("ST_CableRefHeartbeat", itf.CableRefHeartbeat),
    ],
)
def test_structs_agree_field_by_field(
    src: Sources, st_name: str, py: type[ctypes.Structure]
) -> None:
    st = src.types[st_name]
    assert isinstance(st, StructT)
    assert st.packed and py._pack_ == 1  # the pragma, read from blark's tokens
    assert st_name == "ST_" + py.__name__
    assert [f for f, _ in st.fields] == [f[0] for f in py._fields_]  # names and order
    for (fname, ftype), (pname, ptype) in zip(st.fields, py._fields_, strict=True):
        st_type, count = _elementary(ftype)
        elem, n = _ctype_of(ptype)
        assert st_type in itf.ST_TYPES, f"{fname}: unknown ST type {st_type}"
        assert itf.ST_TYPES[st_type] is elem, f"{fname}: {st_type} vs {elem}"
        assert n == count, f"{fname}: {count} elements in ST, {n} in Python"
        # the offset of the layout built from the ST (what the simulated PLC serves)
        assert getattr(st.ctype, fname).offset == getattr(py, pname).offset, fname
    assert ctypes.sizeof(st.ctype) == ctypes.sizeof(py)


@pytest.mark.parametrize("py", [itf.CableRefCommand, itf.CableRefStatus, itf.CableRefHeartbeat])
def test_every_member_naturally_aligned(py: type[ctypes.Structure]) -> None:
    """pack_mode 1 with each member at a multiple of its own size: the layout is the same under
    any pack mode and on ARM controllers (an unaligned LREAL faults or is slow there)."""
    for name, ptype in py._fields_:
        elem, _ = _ctype_of(ptype)
        assert getattr(py, name).offset % ctypes.sizeof(elem) == 0, name
    assert itf.CableRefCommand.setpoints.offset == 112


def test_sizes_fit_one_request() -> None:
    assert ctypes.sizeof(itf.CableRefCommand) == 3956
    assert ctypes.sizeof(itf.CableRefStatus) == 344
    assert ctypes.sizeof(itf.CableRefHeartbeat) == 8
    for sym, t in itf.PC_WRITTEN.items():
        assert ctypes.sizeof(t) <= itf.MAX_WRITE_BYTES, sym
    assert itf.samples_per_chunk(8) == 60 and itf.samples_per_chunk(12) == 40


@pytest.mark.parametrize(
    ("st_name", "py"),
    [
        ("E_CableRefCommand", itf.Command),
        ("E_CableRefState", itf.State),
        ("E_CableRefError", itf.PlcErrorId),
    ],
)
def test_enums_agree(src: Sources, st_name: str, py: type) -> None:
    enum = src.types[st_name]
    assert isinstance(enum, EnumT)
    assert dict(enum.values) == {m.name: m.value for m in py}  # type: ignore[attr-defined]
    assert itf.ST_TYPES[st_name] is itf.ST_TYPES[enum.base]


def test_constants_and_symbols_agree(src: Sources) -> None:
    consts = {k: v for k, (_, v) in src.constants["GVL_CableRefParams"].items()}
    for key in (
        "INTERFACE_VERSION",
        "MAX_CABLES",
        "CHUNK_VALUES",
        "RING_SAMPLES",
        "PREFILL_SAMPLES",
        "HEARTBEAT_TIMEOUT_MS",
        "TORN_TIMEOUT_MS",
        "OWNER_TIMEOUT_MS",
    ):
        assert consts[key] == getattr(itf, key), key
    decl = {n: type_name(t) for n, t, _ in src.gvl_vars["GVL_CableRef"]}
    assert decl == {
        "stCommand": "ST_CableRefCommand",
        "stStatus": "ST_CableRefStatus",
        "stPcHeartbeat": "ST_CableRefHeartbeat",
        "nInterfaceVersion": "UDINT",
    }
    assert {f"{itf.GVL}.{k}" for k in decl} == set(itf.SYMBOLS)
    cmd = src.types["ST_CableRefCommand"]
    status = src.types["ST_CableRefStatus"]
    assert isinstance(cmd, StructT) and isinstance(status, StructT)
    assert _elementary(dict(cmd.fields)["setpoints"])[1] == itf.CHUNK_VALUES
    assert _elementary(dict(status.fields)["lengths_act"])[1] == itf.MAX_CABLES
    assert _elementary(dict(cmd.fields)["client_name"])[1] == itf.CLIENT_NAME_BYTES
    assert _elementary(dict(status.fields)["owner_name"])[1] == itf.CLIENT_NAME_BYTES


def fingerprint(src: Sources) -> str:
    """A hash of every declaration the PC depends on (types, symbols, constants)."""

    def t(x: object) -> object:
        if isinstance(x, StructT):
            return {
                "struct": x.name,
                "packed": x.packed,
                "fields": [(f, t(v)) for f, v in x.fields],
            }
        if isinstance(x, EnumT):
            return {"enum": x.name, "base": x.base, "values": list(x.values)}
        if isinstance(x, ArrayT):
            return {"array": list(x.dims), "of": t(x.elem)}
        return str(x)

    data = {
        "types": {k: t(v) for k, v in sorted(src.types.items()) if not k.startswith("I_")},
        "gvl": [(n, t(v)) for n, v, _ in src.gvl_vars["GVL_CableRef"]],
        "constants": sorted(
            (k, v)
            for k, (_, v) in src.constants["GVL_CableRefParams"].items()
            if k != "INTERFACE_VERSION"
        ),
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def test_interface_version_bumped_with_the_declarations(src: Sources) -> None:
    version = src.constants["GVL_CableRefParams"]["INTERFACE_VERSION"][1]
    fp = fingerprint(src)
    assert FINGERPRINTS.get(version) == fp, (
        f"the interface declarations changed (fingerprint {fp}) without a new "
        f"INTERFACE_VERSION (still {version}): bump it in GVL_CableRefParams and "
        f"cableref.plc.interface, and add {{{version + 1}: {fp!r}}} to FINGERPRINTS"
    )
    assert max(FINGERPRINTS) == version == itf.INTERFACE_VERSION
