"""The Structured Text declarations in plc/twincat agree with cableref.plc.interface."""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import pytest

from cableref.plc import interface as itf

TWINCAT = Path(__file__).resolve().parents[1] / "plc" / "twincat"
_COMMENT = re.compile(r"//[^\n]*|\(\*.*?\*\)", re.S)


def _read(rel: str) -> str:
    return _COMMENT.sub("", (TWINCAT / rel).read_text(encoding="utf-8"))


def parse_struct(rel: str) -> tuple[str, bool, list[tuple[str, str, int]]]:
    """(type name, pack_mode 1?, [(field, elementary type, element count)])."""
    raw = (TWINCAT / rel).read_text(encoding="utf-8")
    packed = "{attribute 'pack_mode' := '1'}" in raw
    text = _read(rel)
    name = re.search(r"TYPE\s+(\w+)\s*:", text)
    body = re.search(r"STRUCT(.*?)END_STRUCT", text, re.S)
    assert name and body, rel
    fields = []
    for m in re.finditer(r"(\w+)\s*:\s*([^;]+);", body.group(1)):
        field, decl = m.group(1), m.group(2).strip()
        arr = re.fullmatch(r"ARRAY\s*\[\s*(\d+)\s*\.\.\s*(\d+)\s*\]\s*OF\s+(\w+)", decl)
        if arr:
            fields.append((field, arr.group(3), int(arr.group(2)) - int(arr.group(1)) + 1))
        else:
            assert re.fullmatch(r"\w+", decl), f"{rel}: unparsed declaration {decl!r}"
            fields.append((field, decl, 1))
    return name.group(1), packed, fields


def parse_enum(rel: str) -> tuple[str, str, dict[str, int]]:
    text = _read(rel)
    m = re.search(r"TYPE\s+(\w+)\s*:\s*\((.*?)\)\s*(\w+)\s*;", text, re.S)
    assert m, rel
    values = {k: int(v) for k, v in re.findall(r"(\w+)\s*:=\s*(\d+)", m.group(2))}
    return m.group(1), m.group(3), values


def _ctype_of(field_type: object) -> tuple[type, int]:
    if hasattr(field_type, "_length_"):
        return field_type._type_, field_type._length_  # type: ignore[attr-defined]
    return field_type, 1  # type: ignore[return-value]


@pytest.mark.parametrize(
    ("rel", "py"),
    [
        ("DUTs/ST_CableRefCommand.st", itf.CableRefCommand),
        ("DUTs/ST_CableRefStatus.st", itf.CableRefStatus),
    ],
)
def test_structs_agree_field_by_field(rel: str, py: type[ctypes.Structure]) -> None:
    name, packed, st_fields = parse_struct(rel)
    assert packed and py._pack_ == 1
    assert name == "ST_" + py.__name__
    py_fields = py._fields_
    assert [f[0] for f in st_fields] == [f[0] for f in py_fields]  # names and order
    offset = 0
    for (fname, st_type, count), (pname, ptype) in zip(st_fields, py_fields, strict=True):
        elem, n = _ctype_of(ptype)
        assert st_type in itf.ST_TYPES, f"{fname}: unknown ST type {st_type}"
        assert itf.ST_TYPES[st_type] is elem, f"{fname}: {st_type} vs {elem}"
        assert n == count, f"{fname}: {count} elements in ST, {n} in Python"
        assert getattr(py, pname).offset == offset, fname
        offset += ctypes.sizeof(elem) * count
    assert offset == ctypes.sizeof(py)


def test_sizes_fit_one_request() -> None:
    assert ctypes.sizeof(itf.CableRefCommand) == 3920
    assert ctypes.sizeof(itf.CableRefStatus) == 296
    for sym, t in itf.PC_WRITTEN.items():
        assert ctypes.sizeof(t) <= itf.MAX_WRITE_BYTES, sym
    assert itf.samples_per_chunk(8) == 60 and itf.samples_per_chunk(12) == 40


@pytest.mark.parametrize(
    ("rel", "py"),
    [
        ("DUTs/E_CableRefCommand.st", itf.Command),
        ("DUTs/E_CableRefState.st", itf.State),
        ("DUTs/E_CableRefError.st", itf.PlcErrorId),
    ],
)
def test_enums_agree(rel: str, py: type) -> None:
    name, base, values = parse_enum(rel)
    assert values == {m.name: m.value for m in py}  # type: ignore[attr-defined]
    assert itf.ST_TYPES[name] is itf.ST_TYPES[base]


def test_constants_and_symbols_agree() -> None:
    text = _read("GVLs/GVL_CableRefParams.st")
    consts = {k: int(v) for k, v in re.findall(r"(\w+)\s*:\s*\w+\s*:=\s*(\d+)\s*;", text)}
    for key in (
        "MAX_CABLES",
        "CHUNK_VALUES",
        "RING_SAMPLES",
        "PREFILL_SAMPLES",
        "HEARTBEAT_TIMEOUT_MS",
        "TORN_TIMEOUT_MS",
    ):
        assert consts[key] == getattr(itf, key), key
    gvl = _read("GVLs/GVL_CableRef.st")
    decl = dict(re.findall(r"(\w+)\s*:\s*(\w+)\s*;", gvl))
    assert decl == {
        "stCommand": "ST_CableRefCommand",
        "stStatus": "ST_CableRefStatus",
        "nPcHeartbeat": "UDINT",
    }
    assert {f"{itf.GVL}.{k}" for k in decl} == set(itf.SYMBOLS)
    name, _, fields = parse_struct("DUTs/ST_CableRefCommand.st")
    assert dict((f, n) for f, _, n in fields)["setpoints"] == itf.CHUNK_VALUES
    _, _, sfields = parse_struct("DUTs/ST_CableRefStatus.st")
    assert dict((f, n) for f, _, n in sfields)["lengths_act"] == itf.MAX_CABLES
