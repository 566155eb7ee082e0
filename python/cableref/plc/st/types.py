"""The type model of the Structured Text: elementary types, arrays, enums, structures (as
``ctypes`` structures: their layout *is* the PLC's), interfaces, the parsed project
(:class:`Sources`) and the two errors of the simulated PLC's Structured Text."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeAlias

from cableref.base.errors import ConfigError, PlcError

#: A ctypes type the PLC memory is made of (a scalar, an array or a structure).
CType: TypeAlias = type[Any]
#: A node of blark's transformed tree (blark ships no type hints).
Node: TypeAlias = Any

INT_TYPES: dict[str, tuple[int, bool, CType]] = {
    # name: (bits, signed, ctype)
    "BYTE": (8, False, ctypes.c_uint8),
    "USINT": (8, False, ctypes.c_uint8),
    "SINT": (8, True, ctypes.c_int8),
    "WORD": (16, False, ctypes.c_uint16),
    "UINT": (16, False, ctypes.c_uint16),
    "INT": (16, True, ctypes.c_int16),
    "DWORD": (32, False, ctypes.c_uint32),
    "UDINT": (32, False, ctypes.c_uint32),
    "DINT": (32, True, ctypes.c_int32),
    "LWORD": (64, False, ctypes.c_uint64),
    "ULINT": (64, False, ctypes.c_uint64),
    "LINT": (64, True, ctypes.c_int64),
    "TIME": (32, False, ctypes.c_uint32),  # ms, as TwinCAT stores it
}
REAL_TYPES: dict[str, CType] = {"REAL": ctypes.c_float, "LREAL": ctypes.c_double}
#: Pseudo types of untyped literals.
INT_LIT = "ANY_INT"
REAL_LIT = "ANY_REAL"


@dataclass(frozen=True)
class ArrayT:
    dims: tuple[tuple[int, int], ...]
    elem: StType

    @property
    def name(self) -> str:
        d = ", ".join(f"{lo}..{hi}" for lo, hi in self.dims)
        return f"ARRAY[{d}] OF {type_name(self.elem)}"


@dataclass(frozen=True)
class EnumT:
    name: str
    base: str
    values: tuple[tuple[str, int], ...]


@dataclass
class StructT:
    """A structure, or a standard function block's instance (``std_fb``: TON, R_TRIG, ...)."""

    name: str
    fields: list[tuple[str, StType]]
    packed: bool
    ctype: CType | None = None
    std_fb: str | None = None

    def __getstate__(self) -> dict[str, Any]:
        # a ctypes class does not pickle: it is made again from the fields (the translated
        # project's cache keeps the types)
        return {k: v for k, v in self.__dict__.items() if k != "ctype"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.ctype = struct_ctype(self)


def struct_ctype(st: StructT) -> CType:
    """The ctypes layout of a structure: packed (pack_mode 1) or naturally aligned."""
    return type(
        st.name,
        (ctypes.LittleEndianStructure,),
        {"_pack_": 1 if st.packed else 8, "_fields_": [(f, ctype_of(t)) for f, t in st.fields]},
    )


@dataclass
class ItfMethod:
    name: str
    inputs: list[tuple[str, StType]]
    outputs: list[tuple[str, StType]]
    returns: StType | None


@dataclass
class ItfT:
    name: str
    methods: dict[str, ItfMethod]


StType: TypeAlias = str | ArrayT | EnumT | StructT | ItfT


def type_name(t: StType) -> str:
    return t if isinstance(t, str) else t.name


def is_int(t: StType) -> bool:
    return (isinstance(t, str) and (t in INT_TYPES or t == INT_LIT)) or isinstance(t, EnumT)


def is_real(t: StType) -> bool:
    return isinstance(t, str) and (t in REAL_TYPES or t == REAL_LIT)


def base_type(t: StType) -> StType:
    """An enum's base type; any other type itself."""
    return t.base if isinstance(t, EnumT) else t


def is_unsigned(t: StType) -> bool:
    b = base_type(t)
    return b == INT_LIT or (isinstance(b, str) and b in INT_TYPES and not INT_TYPES[b][1])


def wider(a: StType, b: StType) -> StType:
    """The type of an arithmetic result of ``a`` and ``b``."""
    if is_real(a) or is_real(b):
        return "LREAL" if "LREAL" in (a, b) or REAL_LIT in (a, b) else "REAL"
    a, b = base_type(a), base_type(b)
    if a == INT_LIT:
        return b
    if b == INT_LIT:
        return a
    if isinstance(a, str) and isinstance(b, str) and a in INT_TYPES and b in INT_TYPES:
        return a if INT_TYPES[a][0] >= INT_TYPES[b][0] else b
    return a


def ctype_of(t: StType) -> CType:
    """The ctypes type of an ST type (BOOL is one byte, as on the PLC)."""
    t = base_type(t)
    if t == "BOOL":
        return ctypes.c_bool
    if isinstance(t, str) and t in INT_TYPES:
        return INT_TYPES[t][2]
    if isinstance(t, str) and t in REAL_TYPES:
        return REAL_TYPES[t]
    if isinstance(t, ArrayT):
        c = ctype_of(t.elem)
        for lo, hi in reversed(t.dims):
            c = c * (hi - lo + 1)
        return c
    if isinstance(t, StructT) and t.ctype is not None:
        return t.ctype
    raise ConfigError(f"no memory layout for type {type_name(t)}")


class StTranslationError(ConfigError):
    """The Structured Text uses something the translator does not run (named, with its line)."""


class StRuntimeError(PlcError):
    """The translated FB failed in a cycle (the PLC would stop with an exception)."""


def where(node: Node, path: Path) -> str:
    """``FILE line N`` of a node of ``path`` (``FILE`` without a known line)."""
    line = getattr(getattr(node, "meta", None), "line", None)
    return f"{path.name} line {line}" if line is not None else path.name


def unsupported(node: Node, path: Path, what: str = "") -> StTranslationError:
    """The error for a construct the translator does not run, naming it, its file and line."""
    text = str(node).strip().splitlines()[0][:60] if node is not None else ""
    detail = f": {what}" if what else ""
    return StTranslationError(
        f"{where(node, path)}: the simulated PLC cannot run {type(node).__name__} `{text}`{detail}"
    )


def int_literal(node: Node) -> int:
    """The value of an integer literal (``42``, ``16#FF``, ``2#1010``, ``1_000``)."""
    text = str(node.value).replace("_", "")
    radix = getattr(node, "base", None)  # blark keeps 16#FF as value "FF", base 16
    if isinstance(radix, int) and radix != 10:
        return int(text, radix)
    for prefix, b in (("2#", 2), ("8#", 8), ("16#", 16)):
        if prefix in text:
            return int(text.split("#", 1)[1], b)
    return int(text)


#: A method of a POU: its declaration (``tf.Method``) and its body (``tf.StatementList``).
MethodParts: TypeAlias = tuple[Node, Node | None]


@dataclass
class Pou:
    name: str
    path: Path
    decl: Node  # tf.FunctionBlock | tf.Program | tf.Interface
    body: Node | None  # tf.StatementList
    methods: dict[str, MethodParts] = field(default_factory=dict)
    #: property -> {"get" / "set": (its declaration ``tf.Property``, its body)}
    properties: dict[str, dict[str, MethodParts]] = field(default_factory=dict)
    actions: dict[str, Node] = field(default_factory=dict)  # action -> its body

    @property
    def is_interface(self) -> bool:
        from blark import transform as tf  # here: the translated project's cache needs no blark

        return isinstance(self.decl, tf.Interface)


#: A GVL's variable: its name, type and initial value (an expression node or None).
GvlVar: TypeAlias = tuple[str, StType, Node | None]
#: A constant's type and value (``bool``, ``int`` or ``float``).
Constant: TypeAlias = tuple[StType, bool | int | float]


@dataclass
class Sources:
    """The parsed project: POUs, types, GVLs (variables and constants)."""

    pous: dict[str, Pou]
    types: dict[str, StType]
    gvl_vars: dict[str, list[GvlVar]]  # GVL -> [(name, type, init expr)]
    constants: dict[str, dict[str, Constant]]  # GVL -> {name: (type, value)}
    paths: dict[str, Path]  # object name -> file
    comments: dict[str, list[str]]  # object name -> comments and pragmas (blark tokens)


__all__ = [
    "INT_LIT",
    "REAL_LIT",
    "ArrayT",
    "EnumT",
    "ItfMethod",
    "ItfT",
    "Pou",
    "Sources",
    "StRuntimeError",
    "StTranslationError",
    "StType",
    "StructT",
    "ctype_of",
    "is_int",
    "is_real",
    "type_name",
]
