"""The symbol table of the simulated PLC: the GVLs' variables with their TwinCAT types, sizes and
places in index group 0x4040, derived from the declarations the ST translator read (and the
ctypes memory it built: its layout is the PLC's), and their ADS encodings: the symbol upload
(0xF00B), the data-type upload (0xF00E), one symbol's entry (0xF009) and the upload info.

Names resolve as TwinCAT's do: case-insensitively, to a GVL variable, a structure member
(``GVL_CableRef.stStatus.heartbeat``) or an array element (``...lengths_cmd[3]``)."""

from __future__ import annotations

import ctypes
import re
import struct
from dataclasses import dataclass, field

from cableref.plc.ams import protocol as p
from cableref.plc.st.types import INT_TYPES, ArrayT, EnumT, StructT, StType, ctype_of, type_name

_ADST_INT = {
    (8, False): p.ADST_UINT8,
    (8, True): p.ADST_INT8,
    (16, False): p.ADST_UINT16,
    (16, True): p.ADST_INT16,
    (32, False): p.ADST_UINT32,
    (32, True): p.ADST_INT32,
    (64, False): p.ADST_UINT64,
    (64, True): p.ADST_INT64,
}
# data-type entry flags
_DT_DATATYPE = 0x1
_DT_DATAITEM = 0x2
_DT_ENUM_INFOS = 0x2000
#: AdsSymbolUploadInfo2 as TwinCAT 3.1 fills it: 64 bytes (a client may ask for the first 24).
_UPLOADINFO_BYTES = 64
_CODEPAGE_1252 = 1252
_FLAG_64BIT_INCLUDES_BASE_TYPES = 0x3
_INDEX = re.compile(r"^([^\[\]]*)((?:\[[^\[\]]*\])*)$")


@dataclass(frozen=True)
class AdsType:
    """A TwinCAT data type as the data-type upload describes it."""

    name: str
    size: int
    adst: int
    base: str = ""  # an array's element type, an enum's base type
    dims: tuple[tuple[int, int], ...] = ()  # an array's bounds
    elem: AdsType | None = None
    members: tuple[tuple[str, AdsType, int], ...] = ()  # a structure's (name, type, offset)
    enum: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True)
class Place:
    """Where a name resolves: its canonical name, its type, its offset in 0x4040."""

    name: str
    type: AdsType
    offset: int

    @property
    def size(self) -> int:
        return self.type.size


def _array_name(t: ArrayT) -> str:
    d = ",".join(f"{lo}..{hi}" for lo, hi in t.dims)
    return f"ARRAY [{d}] OF {type_name(t.elem)}"


@dataclass
class _Types:
    """ST types -> AdsType, each made once (the data-type upload lists each once)."""

    made: dict[str, AdsType] = field(default_factory=dict)

    def of(self, t: StType) -> AdsType:
        key = _array_name(t) if isinstance(t, ArrayT) else type_name(t)
        if key not in self.made:
            self.made[key] = self._make(t, key)
        return self.made[key]

    def _make(self, t: StType, name: str) -> AdsType:
        size = ctypes.sizeof(ctype_of(t))
        if isinstance(t, EnumT):
            base = self.of(t.base)
            return AdsType(name, size, base.adst, base=base.name, enum=t.values)
        if isinstance(t, ArrayT):
            elem = self.of(t.elem)
            return AdsType(name, size, elem.adst, base=elem.name, dims=t.dims, elem=elem)
        if isinstance(t, StructT):
            assert t.ctype is not None
            members = tuple((f, self.of(ft), int(getattr(t.ctype, f).offset)) for f, ft in t.fields)
            return AdsType(name, size, p.ADST_BIGTYPE, members=members)
        if t == "BOOL":
            return AdsType(name, size, p.ADST_BIT)
        if t in ("REAL", "LREAL"):
            return AdsType(name, size, p.ADST_REAL32 if t == "REAL" else p.ADST_REAL64)
        if isinstance(t, str) and t in INT_TYPES:
            bits, signed, _ = INT_TYPES[t]
            return AdsType(name, size, _ADST_INT[(bits, signed)])
        return AdsType(name, size, p.ADST_VOID)


def _z(text: str) -> bytes:
    return text.encode("cp1252", "replace") + b"\0"


def _pad4(raw: bytes) -> bytes:
    return raw + bytes(-len(raw) % 4)


def symbol_entry(place: Place, group: int = p.IG_PLC_DATA) -> bytes:
    """One AdsSymbolEntry (as 0xF009 and the symbol upload give it)."""
    t = place.type
    name, tname, comment = _z(place.name), _z(t.name), _z("")
    head = struct.pack(
        "<IIIIHHHHH",
        group,
        place.offset,
        t.size,
        t.adst,
        0,  # flags
        0,  # legacy array dimension
        len(name) - 1,
        len(tname) - 1,
        len(comment) - 1,
    )
    body = _pad4(head + name + tname + comment)
    return struct.pack("<I", 4 + len(body)) + body


def _array_info(t: AdsType) -> bytes:
    return b"".join(struct.pack("<iI", lo, hi - lo + 1) for lo, hi in t.dims)


def datatype_entry(t: AdsType, member: str | None = None, offset: int = 0) -> bytes:
    """One AdsDatatypeEntry: a type (its members as sub-entries) or, with ``member``, one
    structure member (name, type name, offset)."""
    if member is None:
        name, tname, flags = t.name, t.base, _DT_DATATYPE | (_DT_ENUM_INFOS if t.enum else 0)
        subs = b"".join(datatype_entry(mt, mn, mo) for mn, mt, mo in t.members)
        n_subs = len(t.members)
    else:
        name, tname, flags, subs, n_subs = member, t.name, _DT_DATAITEM, b"", 0
    zn, zt, zc = _z(name), _z(tname), _z("")
    head = struct.pack(
        "<IHHIIIIIHHHHH",
        1,  # version
        0,  # sub-item index
        0,  # PLC interface id
        0,  # reserved
        t.size,
        offset,
        t.adst,
        flags,
        len(zn) - 1,
        len(zt) - 1,
        len(zc) - 1,
        len(t.dims),
        n_subs,
    )
    tail = b""
    if member is None and t.enum:
        fmt = {1: "<B", 2: "<H", 4: "<I", 8: "<Q"}[t.size]
        tail = struct.pack("<H", len(t.enum)) + b"".join(
            struct.pack("<B", len(en)) + _z(en) + struct.pack(fmt, ev) for en, ev in t.enum
        )
    body = _pad4(head + zn + zt + zc + _array_info(t) + subs + tail)
    return struct.pack("<I", 4 + len(body)) + body


class _Region:
    """One GVL's memory (its ctypes structure) at ``base`` in 0x4040."""

    def __init__(self, base: int, gvl: ctypes.Structure) -> None:
        self.base = base
        self.size = ctypes.sizeof(gvl)
        self.gvl = gvl  # keeps the memory alive
        self.view = memoryview((ctypes.c_char * self.size).from_address(ctypes.addressof(gvl)))
        self.view = self.view.cast("B")


class SymbolTable:
    """The served symbols: ``gvls`` (name -> the ctypes memory the FB runs on) typed by
    ``declared`` (name -> [(variable, ST type)], in declaration order)."""

    def __init__(
        self, gvls: dict[str, ctypes.Structure], declared: dict[str, list[tuple[str, StType]]]
    ) -> None:
        types = _Types()
        self.symbols: list[Place] = []
        self._regions: list[_Region] = []
        self._gvl_names: dict[str, str] = {}
        self._vars: dict[str, Place] = {}
        base = 0
        for gname, variables in declared.items():
            g = gvls[gname]
            region = _Region(base, g)
            self._regions.append(region)
            self._gvl_names[gname.lower()] = gname
            for vname, vt in variables:
                at = base + int(getattr(type(g), vname).offset)
                place = Place(f"{gname}.{vname}", types.of(vt), at)
                self.symbols.append(place)
                self._vars[place.name.lower()] = place
            base += region.size + (-region.size % 8)
        self.types = list(types.made.values())
        self.symbol_upload = b"".join(symbol_entry(s) for s in self.symbols)
        self.datatype_upload = b"".join(datatype_entry(t) for t in self.types)
        self.upload_info = struct.pack(
            "<9I28x",
            len(self.symbols),
            len(self.symbol_upload),
            len(self.types),
            len(self.datatype_upload),
            0,  # max dynamic symbols
            0,  # used dynamic symbols
            0,  # invalid dynamic symbols
            _CODEPAGE_1252,
            _FLAG_64BIT_INCLUDES_BASE_TYPES,
        )
        assert len(self.upload_info) == _UPLOADINFO_BYTES

    # --- names
    def resolve(self, name: str) -> Place:
        """The place of ``name`` (case-insensitive; members, array elements); AdsFault 0x710."""
        parts = name.strip().strip("\0").strip().split(".")
        if len(parts) < 2:
            raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)
        head = f"{parts[0]}.{parts[1]}"
        m = _INDEX.match(head)
        if m is None or m.group(1).lower() not in self._vars:
            raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)
        place = _indexed(self._vars[m.group(1).lower()], m.group(2))
        for part in parts[2:]:
            m = _INDEX.match(part)
            if m is None:
                raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)
            place = _indexed(_member(place, m.group(1).strip()), m.group(2))
        return place

    # --- memory (the caller holds the PLC's lock)
    def _region(self, offset: int, length: int) -> tuple[_Region, int]:
        for r in self._regions:
            if r.base <= offset < r.base + r.size:
                if offset + length > r.base + r.size:
                    raise p.AdsFault(p.ERR_INVALID_SIZE)
                return r, offset - r.base
        raise p.AdsFault(p.ERR_INVALID_OFFSET)

    def read(self, offset: int, length: int) -> bytes:
        """``length`` bytes at ``offset`` of 0x4040 (0x703 outside, 0x705 past the end)."""
        r, at = self._region(offset, length)
        return bytes(r.view[at : at + length])

    def write(self, offset: int, data: bytes) -> None:
        r, at = self._region(offset, len(data))
        r.view[at : at + len(data)] = data


def _member(place: Place, name: str) -> Place:
    for mname, mtype, moff in place.type.members:
        if mname.lower() == name.lower():
            return Place(f"{place.name}.{mname}", mtype, place.offset + moff)
    raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)


def _indexed(place: Place, brackets: str) -> Place:
    """``place`` indexed by ``[i]``, ``[i,j]`` or ``[i][j]`` (0x710 out of bounds)."""
    if not brackets:
        return place
    indices = [s.strip() for s in re.findall(r"\[([^\]]*)\]", brackets) for s in s.split(",")]
    t, off, name = place.type, place.offset, place.name
    while indices:
        if not t.dims or t.elem is None or len(indices) < len(t.dims):
            raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)
        take, indices = indices[: len(t.dims)], indices[len(t.dims) :]
        flat = 0
        for text, (lo, hi) in zip(take, t.dims, strict=True):
            try:
                i = int(text)
            except ValueError:
                raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND) from None
            if not lo <= i <= hi:
                raise p.AdsFault(p.ERR_SYMBOL_NOT_FOUND)
            flat = flat * (hi - lo + 1) + (i - lo)
        off += flat * t.elem.size
        name = f"{name}[{','.join(take)}]"
        t = t.elem
    return Place(name, t, off)


__all__ = ["AdsType", "Place", "SymbolTable", "datatype_entry", "symbol_entry"]
