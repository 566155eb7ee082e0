"""Structured Text of the TwinCAT project, parsed by blark and run in Python.

:func:`load_sources` parses every object of the ``.plcproj`` with blark (the TwinCAT 3 parser) and
builds the type model of its DUTs and GVLs: enums, packed structures as ``ctypes`` structures
(their layout *is* the PLC's), global variables and constants. :func:`build` translates one
function block (its body and methods) into Python source **once**, compiles it, and returns an
:class:`StInstance` whose :meth:`~StInstance.cycle` runs one call of the FB. The GVLs are
``ctypes`` memory: the simulated PLC serves exactly those bytes over ADS.

The translated subset is what ``FB_CableRefBridge`` uses: declarations with initial values,
assignments, IF / CASE / FOR / WHILE / REPEAT / EXIT / CONTINUE / RETURN, arithmetic, comparisons,
MOD, AND / OR / XOR / NOT, arrays (bounds checked, as TwinCAT's CheckBounds), structures, enums,
method calls with ``:=`` inputs and ``=>`` outputs, ``THIS^``, and the standard functions MIN,
MAX, ABS, SQRT, LIMIT, SEL, TRUNC and the ``<type>_TO_<type>`` conversions. Anything else is a
:class:`StTranslationError` naming the construct, the file and the line, at start-up.

Semantics kept from TwinCAT: every store is to typed memory (ctypes wraps integers to their width),
operands of AND / OR are both evaluated (no short circuit), REAL to integer conversions round half
away from zero, integer ``/`` truncates towards zero. Not kept: intermediate integer results are not
wrapped to 32 bits (the FB stays far from 2**32).
"""

from __future__ import annotations

import ctypes
import inspect
import itertools
import math
import sys
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blark import transform as tf
from blark.parse import parse as blark_parse

from cableref.base.errors import ConfigError, PlcError
from cableref.plc.project import default_project

# --- the type model ---------------------------------------------------------------------------
_INT_TYPES: dict[str, tuple[int, bool, Any]] = {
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
}
_REAL_TYPES: dict[str, Any] = {"REAL": ctypes.c_float, "LREAL": ctypes.c_double}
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
    name: str
    fields: list[tuple[str, StType]]
    packed: bool
    ctype: Any = None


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


StType = str | ArrayT | EnumT | StructT | ItfT


def type_name(t: StType) -> str:
    return t if isinstance(t, str) else t.name


def is_int(t: StType) -> bool:
    return (isinstance(t, str) and (t in _INT_TYPES or t == INT_LIT)) or isinstance(t, EnumT)


def is_real(t: StType) -> bool:
    return isinstance(t, str) and (t in _REAL_TYPES or t == REAL_LIT)


def _base(t: StType) -> StType:
    return t.base if isinstance(t, EnumT) else t


def ctype_of(t: StType) -> Any:
    """The ctypes type of an ST type (BOOL is one byte, as on the PLC)."""
    t = _base(t)
    if t == "BOOL":
        return ctypes.c_bool
    if isinstance(t, str) and t in _INT_TYPES:
        return _INT_TYPES[t][2]
    if isinstance(t, str) and t in _REAL_TYPES:
        return _REAL_TYPES[t]
    if isinstance(t, ArrayT):
        c = ctype_of(t.elem)
        for lo, hi in reversed(t.dims):
            c = c * (hi - lo + 1)
        return c
    if isinstance(t, StructT):
        return t.ctype
    raise ConfigError(f"no memory layout for type {type_name(t)}")


class StTranslationError(ConfigError):
    """The Structured Text uses something the translator does not run (named, with its line)."""


class StRuntimeError(PlcError):
    """The translated FB failed in a cycle (the PLC would stop with an exception)."""


def _where(node: Any, path: Path) -> str:
    line = getattr(getattr(node, "meta", None), "line", None)
    return f"{path.name} line {line}" if line is not None else path.name


def _unsupported(node: Any, path: Path, what: str = "") -> StTranslationError:
    text = str(node).strip().splitlines()[0][:60] if node is not None else ""
    detail = f": {what}" if what else ""
    return StTranslationError(
        f"{_where(node, path)}: the simulated PLC cannot run {type(node).__name__} `{text}`{detail}"
    )


# --- parsed sources ---------------------------------------------------------------------------
@dataclass
class Pou:
    name: str
    path: Path
    decl: Any  # tf.FunctionBlock | tf.Program | tf.Interface
    body: Any | None  # tf.StatementList
    methods: dict[str, tuple[Any, Any | None]] = field(default_factory=dict)  # (tf.Method, body)


@dataclass
class Sources:
    """The parsed project: POUs, types, GVLs (variables and constants)."""

    pous: dict[str, Pou]
    types: dict[str, StType]
    gvl_vars: dict[str, list[tuple[str, StType, Any]]]  # GVL -> [(name, type, init expr)]
    constants: dict[str, dict[str, tuple[StType, Any]]]  # GVL -> {name: (type, value)}
    paths: dict[str, Path]  # object name -> file
    comments: dict[str, list[str]]  # object name -> comments and pragmas (blark tokens)


def load_sources(plcproj: Path) -> Sources:
    """Parse every object of ``plcproj`` with blark; StTranslationError on a parse failure."""
    pous: dict[str, Pou] = {}
    decls: list[tuple[str, Path, Any]] = []
    comments: dict[str, list[str]] = {}
    paths: dict[str, Path] = {}
    for res in blark_parse(plcproj):
        path = Path(res.filename) if res.filename else plcproj
        if res.exception is not None:
            raise StTranslationError(f"{path.name}: blark cannot parse it: {res.exception}")
        ident = res.identifier or ""
        obj, _, part = ident.partition("/")
        top, _, meth = obj.partition(".")
        paths.setdefault(top, path)
        comments.setdefault(top, []).extend(str(c) for c in res.comments)
        items = res.transform().items
        for item in items:
            if isinstance(item, tf.FunctionBlock | tf.Program | tf.Interface):
                pous[top] = Pou(top, path, item, None)
            elif isinstance(item, tf.Method):
                pou = pous[top]
                pou.methods[meth] = (item, pou.methods.get(meth, (None, None))[1])
            elif isinstance(item, tf.StatementList):
                pou = pous[top]
                if meth:
                    pou.methods[meth] = (pou.methods[meth][0], item)
                else:
                    pou.body = item
            else:
                decls.append((top, path, item))
    src = Sources(pous, {}, {}, {}, paths, comments)
    _build_types(src, decls)
    return src


def _build_types(src: Sources, decls: list[tuple[str, Path, Any]]) -> None:
    # enums first (structures use them), then structures, then GVLs (constants first)
    dtypes = [(n, p, d) for n, p, d in decls if isinstance(d, tf.DataTypeDeclaration)]
    for _name, path, d in dtypes:
        dd = d.declaration
        if isinstance(dd, tf.EnumeratedTypeDeclaration):
            spec = dd.init.spec
            values = []
            nxt = 0
            for v in spec.values or []:
                if v.value is not None:
                    if not isinstance(v.value, tf.Integer):
                        raise _unsupported(v, path, "enum values must be integer literals")
                    nxt = _int_literal(v.value)
                values.append((str(v.name), nxt))
                nxt += 1
            base = str(spec.type_name) if spec.type_name else "INT"
            src.types[str(dd.name)] = EnumT(str(dd.name), base, tuple(values))
    for name, path, d in dtypes:
        dd = d.declaration
        if isinstance(dd, tf.StructureTypeDeclaration):
            if dd.extends is not None:
                raise _unsupported(dd, path, "EXTENDS")
            packed = any("'pack_mode' := '1'" in c for c in src.comments.get(name, []))
            fields: list[tuple[str, StType]] = []
            for el in dd.declarations:
                t = _spec_type(src, el.init, path)
                if getattr(el.init, "value", None) is not None:
                    raise _unsupported(el, path, "initial values in structures")
                for dv in el.variables:
                    fields.append((str(dv.variable.name), t))
            st = StructT(str(dd.name), fields, packed)
            st.ctype = type(
                str(dd.name),
                (ctypes.LittleEndianStructure,),
                {
                    "_pack_": 1 if packed else 8,
                    "_fields_": [(f, ctype_of(t)) for f, t in fields],
                },
            )
            src.types[st.name] = st
        elif not isinstance(dd, tf.EnumeratedTypeDeclaration):
            raise _unsupported(dd, path)
    for name, path, d in decls:
        if isinstance(d, tf.GlobalVariableDeclarations):
            const = d.attrs is not None and "constant" in str(d.attrs).lower()
            for gv in d.items:
                t = _spec_type(src, gv.init, path)
                value = getattr(gv.init, "value", None)
                for var in gv.spec.variables:
                    if const:
                        v = _const_eval(src, value, t, path)
                        src.constants.setdefault(name, {})[str(var)] = (t, v)
                    else:
                        src.gvl_vars.setdefault(name, []).append((str(var), t, value))
        elif not isinstance(d, tf.DataTypeDeclaration):
            raise _unsupported(d, path)
    for pou in src.pous.values():
        if isinstance(pou.decl, tf.Interface):
            src.types[pou.name] = ItfT(pou.name, {})
    for pou in src.pous.values():
        if isinstance(pou.decl, tf.Interface):
            itf = src.types[pou.name]
            assert isinstance(itf, ItfT)
            for mname, (m, _) in pou.methods.items():
                blocks = _var_blocks(src, m.declarations, pou.path)
                ret = _spec_type(src, m.return_type, pou.path) if m.return_type else None
                itf.methods[mname] = ItfMethod(
                    mname,
                    [(n, t) for k, n, t, _ in blocks if k == "input"],
                    [(n, t) for k, n, t, _ in blocks if k == "output"],
                    ret,
                )


def _int_literal(node: Any) -> int:
    text = str(node.value).replace("_", "")
    radix = getattr(node, "base", None)  # blark keeps 16#FF as value "FF", base 16
    if isinstance(radix, int) and radix != 10:
        return int(text, radix)
    base = {"2#": 2, "8#": 8, "16#": 16}
    for prefix, b in base.items():
        if prefix in text:
            return int(text.split("#", 1)[1], b)
    return int(text)


def _spec_type(src: Sources, init: Any, path: Path) -> StType:
    """The type of a declaration's initialisation (TypeInitialization, ArrayTypeInitialization)."""
    spec = getattr(init, "spec", init)
    if isinstance(spec, tf.ArraySpecification):
        dims = []
        for sr in spec.subranges:
            if not isinstance(sr, tf.PartialSubrange):
                raise _unsupported(spec, path, "arrays need fixed bounds")
            dims.append(
                (
                    int(_const_eval(src, sr.start, "DINT", path)),
                    int(_const_eval(src, sr.stop, "DINT", path)),
                )
            )
        elem = spec.type
        ename = getattr(elem, "type_name", None) or getattr(elem, "type", None)
        if getattr(elem, "indirection", None):
            raise _unsupported(spec, path, "pointers and references")
        return ArrayT(tuple(dims), _named_type(src, str(ename), spec, path))
    if isinstance(spec, tf.SimpleSpecification):
        return _named_type(src, str(spec.type), spec, path)
    if isinstance(spec, tf.DataType):
        return _named_type(src, str(spec.type_name), spec, path)
    raise _unsupported(spec, path, "declaration type")


def _named_type(src: Sources, name: str, node: Any, path: Path) -> StType:
    if name in _INT_TYPES or name in _REAL_TYPES or name == "BOOL":
        return name
    if name in src.types:
        return src.types[name]
    if name in src.pous and isinstance(src.pous[name].decl, tf.Interface):
        return ItfT(name, {})  # completed once every interface is read
    raise _unsupported(node, path, f"unknown type {name}")


def _const_eval(src: Sources, expr: Any, t: StType, path: Path) -> Any:
    if expr is None:
        return 0.0 if is_real(t) else (False if t == "BOOL" else 0)
    tr = _Translator(src, path, {}, {}, None)
    code, _ = tr.expr(expr)
    return eval(code, tr.namespace())  # noqa: S307 - code generated from the parsed ST


# --- the translator ---------------------------------------------------------------------------
def _round_half_away(x: float) -> int:
    if not math.isfinite(x):
        raise StRuntimeError(f"conversion of {x} to an integer")
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def _wrap(x: int, bits: int, signed: bool) -> int:
    x &= (1 << bits) - 1
    if signed and x >= 1 << (bits - 1):
        x -= 1 << bits
    return x


def _ix(i: int, lo: int, hi: int, where: str) -> int:
    if lo <= i <= hi:
        return i - lo
    raise StRuntimeError(f"{where}: array index {i} outside [{lo}..{hi}]")


def _idiv(a: int, b: int) -> int:
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def _imod(a: int, b: int) -> int:
    return a - _idiv(a, b) * b


def _acopy(dst: Any, src: Any) -> None:
    if isinstance(src, ctypes.Array) and type(src) is type(dst):
        ctypes.memmove(ctypes.addressof(dst), ctypes.addressof(src), ctypes.sizeof(dst))
    else:
        dst[:] = list(src)


def _co(result: Any, *setters: Callable[[Any], None]) -> Any:
    """A call with ``=>`` outputs: a Python method returns ``(ret, out1, out2, ...)``."""
    for s, v in zip(setters, result[1:], strict=True):
        s(v)
    return result[0]


_HELPERS: dict[str, Any] = {
    "_ix": _ix,
    "_idiv": _idiv,
    "_imod": _imod,
    "_acopy": _acopy,
    "_co": _co,
    "_round": _round_half_away,
    "_wrap": _wrap,
    "_sqrt": math.sqrt,
    "_trunc": math.trunc,
}

_BINOPS = {
    "+": "+",
    "-": "-",
    "*": "*",
    "=": "==",
    "<>": "!=",
    "<": "<",
    ">": ">",
    "<=": "<=",
    ">=": ">=",
}
_LOGIC = {"AND": "&", "OR": "|", "XOR": "^", "&": "&"}


@dataclass
class _Scope:
    """Where names resolve: the method's own variables (``m``), the FB's (``v``)."""

    method_vars: dict[str, StType]
    fb_vars: dict[str, StType]
    return_name: str | None = None


class _Translator:
    def __init__(
        self,
        src: Sources,
        path: Path,
        fb_vars: dict[str, StType],
        fb_methods: dict[str, tuple[Any, Any | None]],
        constants_override: Mapping[str, Any] | None,
    ) -> None:
        self.src = src
        self.path = path
        self.fb_vars = fb_vars
        self.fb_methods = fb_methods
        self.scope = _Scope({}, fb_vars)
        self.lines: list[str] = []
        self.line_map: dict[int, int] = {}  # generated line -> ST line
        self.const_override = dict(constants_override or {})
        self.tmp = itertools.count()
        # name -> expression: structures and arrays of the GVLs and of the FB live at fixed
        # addresses, so their ctypes views are made once, not at every access in every cycle
        self.prebound: dict[str, str] = {}

    def namespace(self) -> dict[str, Any]:
        ns = dict(_HELPERS)
        return ns

    # -- names and types
    def _const(self, gvl: str, name: str, node: Any) -> tuple[str, StType]:
        t, value = self.src.constants[gvl][name]
        value = self.const_override.get(f"{gvl}.{name}", value)
        return repr(value), t

    def where(self, node: Any) -> str:
        return _where(node, self.path)

    def variable(self, node: Any) -> tuple[str, StType]:
        """An lvalue or rvalue: ``x``, ``a.b[i, j].c``, ``THIS^.x``, ``E_Enum.MEMBER``."""
        if isinstance(node, tf.SimpleVariable):
            if node.dereferenced:
                raise _unsupported(node, self.path, "pointer dereference")
            return self._name(str(node.name), node)
        if not isinstance(node, tf.MultiElementVariable):
            raise _unsupported(node, self.path)
        head = str(node.name.name)
        elements = list(node.elements)
        if head == "THIS" and node.name.dereferenced or (head == "THIS" and node.dereferenced):
            first = elements.pop(0)
            if not isinstance(first, tf.FieldSelector):
                raise _unsupported(node, self.path, "THIS^ without a field")
            fname = str(first.field.name)
            if fname not in self.fb_vars:
                raise _unsupported(node, self.path, f"THIS^.{fname}: no such FB variable")
            code, t = self._fb_var(fname)
        elif head in self.src.constants and elements and isinstance(elements[0], tf.FieldSelector):
            first = elements.pop(0)
            code, t = self._const(head, str(first.field.name), node)
            if elements:
                raise _unsupported(node, self.path, "a field of a constant")
            return code, t
        elif head in self.src.gvl_vars:
            code, t = f"G_{head}", ("GVL", head)  # type: ignore[assignment]
            first = elements.pop(0)
            if not isinstance(first, tf.FieldSelector):
                raise _unsupported(node, self.path)
            fname = str(first.field.name)
            gtypes = {n: vt for n, vt, _ in self.src.gvl_vars[head]}
            if fname not in gtypes:
                raise _unsupported(node, self.path, f"{head} has no variable {fname}")
            code, t = f"{code}.{fname}", gtypes[fname]
            code = self._bind(code, t)
        elif head in self.src.types and isinstance(self.src.types[head], EnumT):
            enum = self.src.types[head]
            assert isinstance(enum, EnumT)
            if len(elements) != 1 or not isinstance(elements[0], tf.FieldSelector):
                raise _unsupported(node, self.path, "enum member")
            member = str(elements[0].field.name)
            values = dict(enum.values)
            if member not in values:
                raise _unsupported(node, self.path, f"{head} has no member {member}")
            return repr(values[member]), enum
        else:
            code, t = self._name(head, node.name)
        for el in elements:
            if isinstance(el, tf.FieldSelector):
                if el.dereferenced:
                    raise _unsupported(node, self.path, "pointer dereference")
                fname = str(el.field.name)
                if not isinstance(t, StructT):
                    raise _unsupported(node, self.path, f".{fname} of a non-structure")
                ftypes = dict(t.fields)
                if fname not in ftypes:
                    raise _unsupported(node, self.path, f"{t.name} has no field {fname}")
                code, t = f"{code}.{fname}", ftypes[fname]
                code = self._bind(code, t)
            elif isinstance(el, tf.SubscriptList):
                if not isinstance(t, ArrayT) or len(el.subscripts) != len(t.dims):
                    raise _unsupported(node, self.path, "subscripts do not match the array")
                where = repr(self.where(node))
                for sub, (lo, hi) in zip(el.subscripts, t.dims, strict=True):
                    sc, st = self.expr(sub)
                    if not is_int(st):
                        raise _unsupported(node, self.path, "a non-integer subscript")
                    if lo == 0 and sc.replace(".", "").replace("_", "").isalnum():
                        # a plain name: checked inline (no call), evaluated twice harmlessly
                        ix = f"({sc} if 0 <= {sc} <= {hi} else _ix({sc}, 0, {hi}, {where}))"
                    else:
                        ix = f"_ix({sc}, {lo}, {hi}, {where})"
                    code = f"{code}[{ix}]"
                t = t.elem
            else:
                raise _unsupported(node, self.path)
        return code, t

    def _fb_var(self, name: str) -> tuple[str, StType]:
        t = self.fb_vars[name]
        if isinstance(t, ItfT):
            return f"self.{name}", t
        return self._bind(f"v.{name}", t), t

    def _bind(self, code: str, t: StType) -> str:
        """A pre-made view for a fixed aggregate (``v.aRing``, ``G_GVL.stStatus``), else code."""
        if (
            not isinstance(t, StructT | ArrayT)
            or not code.replace(".", "").replace("_", "").isalnum()
        ):
            return code
        if not code.startswith(("G_", "v.", "P_")):
            return code
        name = "P_" + code.replace(".", "__")
        self.prebound.setdefault(name, code)
        return name

    def _name(self, name: str, node: Any) -> tuple[str, StType]:
        if name in self.scope.method_vars:
            return f"m.{name}", self.scope.method_vars[name]
        if name in self.fb_vars:
            return self._fb_var(name)
        raise _unsupported(node, self.path, f"unknown name {name}")

    # -- expressions
    def expr(self, e: Any) -> tuple[str, StType]:
        if isinstance(e, tf.Integer):
            if e.type_name:
                tn = str(e.type_name)
                return repr(_int_literal(e)), tn if tn in _INT_TYPES else INT_LIT
            return repr(_int_literal(e)), INT_LIT
        if isinstance(e, tf.Real):
            return repr(float(str(e.value).replace("_", ""))), REAL_LIT
        if isinstance(e, tf.Boolean):
            return ("True" if str(e.value).upper() in ("TRUE", "1") else "False"), "BOOL"
        if isinstance(e, tf.SimpleVariable | tf.MultiElementVariable):
            code, t = self.variable(e)
            return code, t
        if isinstance(e, tf.EnumeratedValue):
            tname, member = str(e.type_name or ""), str(e.name)
            if not tname and "." in member:
                tname, member = member.split(".", 1)
            enum = self.src.types.get(tname)
            if not isinstance(enum, EnumT) or member not in dict(enum.values):
                raise _unsupported(e, self.path, f"unknown enum member {tname}.{member}")
            return repr(dict(enum.values)[member]), enum
        if isinstance(e, tf.ParenthesizedExpression):
            code, t = self.expr(e.expr)
            return f"({code})", t
        if isinstance(e, tf.UnaryOperation):
            code, t = self.expr(e.expr)
            op = str(e.op).upper()
            if op == "NOT":
                if t == "BOOL":
                    return f"(not {code})", "BOOL"
                if is_int(t) and isinstance(_base(t), str) and _base(t) in _INT_TYPES:
                    bits, signed, _ = _INT_TYPES[str(_base(t))]
                    return f"_wrap(~{code}, {bits}, {signed})", t
                raise _unsupported(e, self.path, "NOT of this type")
            if op == "-":
                return f"(-{code})", t
            if op == "+":
                return code, t
            raise _unsupported(e, self.path, f"operator {op}")
        if isinstance(e, tf.BinaryOperation):
            return self._binary(e)
        if isinstance(e, tf.FunctionCall):
            return self.call(e, statement=False)
        raise _unsupported(e, self.path)

    def _binary(self, e: Any) -> tuple[str, StType]:
        a, ta = self.expr(e.left)
        b, tb = self.expr(e.right)
        op = str(e.op).upper()
        if op in _LOGIC:
            if ta == "BOOL" and tb == "BOOL":
                return f"(bool({a}) {_LOGIC[op]} bool({b}))", "BOOL"
            if is_int(ta) and is_int(tb):
                return f"({a} {_LOGIC[op]} {b})", _wider(ta, tb)
            raise _unsupported(e, self.path, f"{op} of {type_name(ta)} and {type_name(tb)}")
        if op in ("AND_THEN", "OR_ELSE"):
            py = "and" if op == "AND_THEN" else "or"
            return f"({a} {py} {b})", "BOOL"
        numeric = (is_int(ta) or is_real(ta)) and (is_int(tb) or is_real(tb))
        if op in _BINOPS:
            if op in ("=", "<>"):
                ok = numeric or (ta == tb == "BOOL") or (_base(ta) == _base(tb))
            else:
                ok = numeric
            if not ok:
                raise _unsupported(e, self.path, f"{op} of {type_name(ta)} and {type_name(tb)}")
            t: StType = "BOOL" if op in ("=", "<>", "<", ">", "<=", ">=") else _wider(ta, tb)
            return f"({a} {_BINOPS[op]} {b})", t
        if op == "/":
            if is_real(ta) or is_real(tb):
                return f"({a} / {b})", _wider(ta, tb)
            if numeric:
                return f"_idiv({a}, {b})", _wider(ta, tb)
        if op == "MOD" and is_int(ta) and is_int(tb):
            if _unsigned(ta) and _unsigned(tb):
                return f"({a} % {b})", _wider(ta, tb)
            return f"_imod({a}, {b})", _wider(ta, tb)
        raise _unsupported(e, self.path, f"operator {op} on {type_name(ta)}, {type_name(tb)}")

    # -- calls
    def call(self, e: Any, statement: bool) -> tuple[str, StType]:
        name = e.name
        if isinstance(name, tf.SimpleVariable) and not e.dereferenced:
            fname = str(name.name)
            if fname in self.fb_methods:
                return self._method_call(e, fname)
            if not statement:
                return self._std_call(e, fname)
        if (
            isinstance(name, tf.MultiElementVariable)
            and len(name.elements) == 1
            and isinstance(name.elements[0], tf.FieldSelector)
        ):
            obj, t = self.variable(name.name)
            if isinstance(t, ItfT):
                return self._itf_call(e, obj, t, str(name.elements[0].field.name))
        raise _unsupported(e, self.path, "call of something other than a method or function")

    def _params(self, e: Any) -> tuple[list[tuple[str, Any]], list[tuple[str, Any]]]:
        ins, outs = [], []
        for p in e.parameters:
            if isinstance(p, tf.OutputParameterAssignment):
                if p.inverted:
                    raise _unsupported(e, self.path, "inverted output (=> NOT)")
                outs.append((str(p.name.name), p.value))
            elif p.name is None:
                raise _unsupported(e, self.path, "positional arguments to a method")
            else:
                ins.append((str(p.name.name), p.value))
        return ins, outs

    def _setter(self, target: Any, t_src: StType) -> str:
        code, t = self.variable(target)
        return self._store_lambda(code, t, target)

    def _store_lambda(self, code: str, t: StType, node: Any) -> str:
        if isinstance(t, ArrayT):
            return f"(lambda x: _acopy({code}, x))"
        if isinstance(t, StructT | ItfT):
            raise _unsupported(node, self.path, "a structure or interface output")
        obj, _, last = code.rpartition(".")
        if code.endswith("]"):
            # a[i] -> a.__setitem__(i, x)
            depth = 0
            for k in range(len(code) - 1, -1, -1):
                depth += {"]": 1, "[": -1}.get(code[k], 0)
                if depth == 0:
                    return f"(lambda x: {code[:k]}.__setitem__({code[k + 1 : -1]}, x))"
        return f"(lambda x: setattr({obj}, {last!r}, x))"

    def _method_call(self, e: Any, fname: str) -> tuple[str, StType]:
        m, _ = self.fb_methods[fname]
        blocks = _var_blocks(self.src, m.declarations, self.path)
        inputs = {n: t for k, n, t, _ in blocks if k == "input"}
        outputs = {n: t for k, n, t, _ in blocks if k == "output"}
        ins, outs = self._params(e)
        args = []
        for n, val in ins:
            if n not in inputs:
                raise _unsupported(e, self.path, f"{fname} has no input {n}")
            code, _ = self.expr(val)
            args.append(f"{n}={code}")
        call = f"self.{fname}({', '.join(args)})"
        ret = _spec_type(self.src, m.return_type, self.path) if m.return_type else None
        if outs:
            setters = []
            for n, target in outs:
                if n not in outputs:
                    raise _unsupported(e, self.path, f"{fname} has no output {n}")
                setters.append(self._setter(target, outputs[n]))
            order = [n for k, n, _, _ in blocks if k == "output"]
            if [n for n, _ in outs] != order[: len(outs)]:
                raise _unsupported(e, self.path, "outputs must be given in declaration order")
            call = f"_co({call}, {', '.join(setters)})"
        return call, ret if ret is not None else "VOID"

    def _itf_call(self, e: Any, obj: str, itf: ItfT, mname: str) -> tuple[str, StType]:
        full = self.src.types[itf.name]
        assert isinstance(full, ItfT)
        if mname not in full.methods:
            raise _unsupported(e, self.path, f"{itf.name} has no method {mname}")
        meth = full.methods[mname]
        ins, outs = self._params(e)
        inputs = dict(meth.inputs)
        args = []
        for n, val in ins:
            if n not in inputs:
                raise _unsupported(e, self.path, f"{itf.name}.{mname} has no input {n}")
            code, t = self.expr(val)
            args.append(f"{n}={'list(' + code + ')' if isinstance(t, ArrayT) else code}")
        call = f"{obj}.{mname}({', '.join(args)})"
        if meth.outputs:
            by_name = dict(outs)
            setters = []
            for n, t in meth.outputs:  # Python returns every output, in declaration order
                if n in by_name:
                    setters.append(self._setter(by_name[n], t))
                else:
                    setters.append("(lambda x: None)")
            unknown = set(by_name) - {n for n, _ in meth.outputs}
            if unknown:
                raise _unsupported(e, self.path, f"{itf.name}.{mname} has no output {unknown}")
            call = f"_co({call}, {', '.join(setters)})"
        return call, meth.returns if meth.returns is not None else "VOID"

    def _std_call(self, e: Any, fname: str) -> tuple[str, StType]:
        ins, outs = self._params_positional(e)
        args = [self.expr(a) for a in ins]
        up = fname.upper()
        if "_TO_" in up:
            a, b = up.split("_TO_", 1)
            known = set(_INT_TYPES) | set(_REAL_TYPES) | {"BOOL"}
            if a in known and b in known and len(args) == 1:
                ((x, _),) = args
                if b in _REAL_TYPES:
                    return f"float({x})", b
                if b == "BOOL":
                    return f"({x} != 0)", "BOOL"
                bits, signed, _ = _INT_TYPES[b]
                if a in _REAL_TYPES:
                    return f"_wrap(_round({x}), {bits}, {signed})", b
                return f"_wrap(int({x}), {bits}, {signed})", b
        if up in ("MIN", "MAX") and len(args) >= 2:
            t = args[0][1]
            for _, ti in args[1:]:
                t = _wider(t, ti)
            return f"{up.lower()}({', '.join(c for c, _ in args)})", t
        if up == "ABS" and len(args) == 1:
            return f"abs({args[0][0]})", args[0][1]
        if up == "SQRT" and len(args) == 1:
            return f"_sqrt({args[0][0]})", "LREAL"
        if up == "TRUNC" and len(args) == 1:
            return f"_trunc({args[0][0]})", "DINT"
        if up == "LIMIT" and len(args) == 3:
            (lo, t1), (x, t2), (hi, t3) = args
            return f"min(max({x}, {lo}), {hi})", _wider(_wider(t1, t2), t3)
        if up == "SEL" and len(args) == 3:
            (g, _), (a0, t0), (a1, t1) = args
            return f"({a1} if {g} else {a0})", _wider(t0, t1)
        raise _unsupported(e, self.path, f"function {fname}")

    def _params_positional(self, e: Any) -> tuple[list[Any], list[Any]]:
        ins = []
        for p in e.parameters:
            if not isinstance(p, tf.InputParameterAssignment) or p.name is not None:
                raise _unsupported(e, self.path, "named or output arguments to a function")
            ins.append(p.value)
        return ins, []

    # -- statements
    def emit(self, indent: int, text: str, node: Any = None) -> None:
        self.lines.append("    " * indent + text)
        line = getattr(getattr(node, "meta", None), "line", None)
        if line is not None:
            self.line_map[len(self.lines)] = line

    def block(self, stl: Any, indent: int, in_loop: bool = False) -> None:
        stmts = list(stl.statements) if stl is not None else []
        if not stmts:
            self.emit(indent, "pass")
        for s in stmts:
            self.statement(s, indent, in_loop)

    def statement(self, s: Any, ind: int, in_loop: bool) -> None:
        if isinstance(s, tf.AssignmentStatement):
            value, tv = self.expr(s.expression)
            for target in s.variables:
                code, t = self.variable(target)
                self._check_assign(s, t, tv)
                if isinstance(t, ArrayT):
                    self.emit(ind, f"_acopy({code}, {value})", s)
                elif isinstance(t, StructT):
                    self.emit(ind, f"_acopy_struct({code}, {value})", s)
                elif code.startswith("self."):
                    raise _unsupported(s, self.path, "assigning an interface variable")
                else:
                    self.emit(ind, f"{code} = {value}", s)
        elif isinstance(s, tf.FunctionCallStatement):
            code, _ = self.call(s, statement=True)
            self.emit(ind, code, s)
        elif isinstance(s, tf.IfStatement):
            c, t = self.expr(s.if_expression)
            self._want_bool(s, t)
            self.emit(ind, f"if {c}:", s)
            self.block(s.statements, ind + 1, in_loop)
            for ei in s.else_ifs:
                c, t = self.expr(ei.if_expression)
                self._want_bool(s, t)
                self.emit(ind, f"elif {c}:", ei)
                self.block(ei.statements, ind + 1, in_loop)
            if s.else_clause is not None:
                self.emit(ind, "else:", s.else_clause)
                self.block(s.else_clause.statements, ind + 1, in_loop)
        elif isinstance(s, tf.CaseStatement):
            c, _ = self.expr(s.expression)
            tmp = f"_case{next(self.tmp)}"
            self.emit(ind, f"{tmp} = {c}", s)
            kw = "if"
            for el in s.cases:
                conds = []
                for match in el.matches:
                    if isinstance(match, tf.PartialSubrange):
                        lo, _ = self.expr(match.start)
                        hi, _ = self.expr(match.stop)
                        conds.append(f"{lo} <= {tmp} <= {hi}")
                    else:
                        mc, _ = self.expr(match)
                        conds.append(f"{tmp} == {mc}")
                self.emit(ind, f"{kw} {' or '.join(conds)}:", el)
                self.block(el.statements, ind + 1, in_loop)
                kw = "elif"
            if s.else_clause is not None:
                self.emit(ind, "else:" if s.cases else "if True:", s.else_clause)
                self.block(s.else_clause.statements, ind + 1, in_loop)
        elif isinstance(s, tf.ForStatement):
            ctl, t = self.variable(s.control)
            if not is_int(t):
                raise _unsupported(s, self.path, "a non-integer FOR variable")
            lo, _ = self.expr(s.from_)
            hi, _ = self.expr(s.to)
            step = 1
            if s.step is not None:
                if not isinstance(s.step, tf.Integer):
                    raise _unsupported(s, self.path, "a FOR step other than an integer literal")
                step = _int_literal(s.step)
            end = f"({hi}) + 1" if step > 0 else f"({hi}) - 1"
            tmp = f"_i{next(self.tmp)}"
            self.emit(ind, f"for {tmp} in range({lo}, {end}, {step}):", s)
            self.emit(ind + 1, f"{ctl} = {tmp}", s)
            self.block(s.statements, ind + 1, True)
        elif isinstance(s, tf.WhileStatement):
            c, t = self.expr(s.expression)
            self._want_bool(s, t)
            self.emit(ind, f"while {c}:", s)
            self.block(s.statements, ind + 1, True)
        elif isinstance(s, tf.RepeatStatement):
            self.emit(ind, "while True:", s)
            self.block(s.statements, ind + 1, True)
            c, t = self.expr(s.expression)
            self._want_bool(s, t)
            self.emit(ind + 1, f"if {c}:", s)
            self.emit(ind + 2, "break", s)
        elif isinstance(s, tf.ExitStatement | tf.ContinueStatement):
            if not in_loop:
                raise _unsupported(s, self.path, "outside a loop")
            self.emit(ind, "break" if isinstance(s, tf.ExitStatement) else "continue", s)
        elif isinstance(s, tf.ReturnStatement):
            rn = self.scope.return_name
            self.emit(ind, f"return m.{rn}" if rn else "return", s)
        elif isinstance(s, tf.NoOpStatement):
            self.emit(ind, "pass", s)
        else:
            raise _unsupported(s, self.path)

    def _want_bool(self, node: Any, t: StType) -> None:
        if t != "BOOL":
            raise _unsupported(node, self.path, f"a condition of type {type_name(t)}")

    def _check_assign(self, node: Any, t: StType, tv: StType) -> None:
        if isinstance(t, ArrayT | StructT) or isinstance(tv, ArrayT | StructT):
            if t != tv:
                raise _unsupported(node, self.path, f"{type_name(tv)} into {type_name(t)}")
            return
        if tv == "VOID":
            raise _unsupported(node, self.path, "the value of a call without a result")
        if is_real(tv) and is_int(t):
            raise _unsupported(node, self.path, "a REAL into an integer without conversion")
        if (t == "BOOL") != (tv == "BOOL"):
            raise _unsupported(node, self.path, f"{type_name(tv)} into {type_name(t)}")


def _unsigned(t: StType) -> bool:
    b = _base(t)
    return b == INT_LIT or (isinstance(b, str) and b in _INT_TYPES and not _INT_TYPES[b][1])


def _wider(a: StType, b: StType) -> StType:
    if is_real(a) or is_real(b):
        return "LREAL" if "LREAL" in (a, b) or REAL_LIT in (a, b) else "REAL"
    a, b = _base(a), _base(b)
    if a == INT_LIT:
        return b
    if b == INT_LIT:
        return a
    if isinstance(a, str) and isinstance(b, str) and a in _INT_TYPES and b in _INT_TYPES:
        return a if _INT_TYPES[a][0] >= _INT_TYPES[b][0] else b
    return a


def _var_blocks(src: Sources, blocks: list[Any], path: Path) -> list[tuple[str, str, StType, Any]]:
    """[(kind, name, type, init)] of a POU's declaration blocks (input, output, var)."""
    out = []
    kinds = {
        tf.InputDeclarations: "input",
        tf.OutputDeclarations: "output",
        tf.VariableDeclarations: "var",
    }
    for b in blocks:
        kind = kinds.get(type(b))
        if kind is None:
            raise _unsupported(b, path, "this kind of VAR block")
        if getattr(b, "attrs", None):
            raise _unsupported(b, path, f"VAR attributes {b.attrs}")
        for item in b.items:
            if not isinstance(
                item, tf.VariableOneInitDeclaration | tf.ArrayVariableInitDeclaration
            ):
                raise _unsupported(item, path, "this kind of declaration")
            t = _spec_type(src, item.init, path)
            for dv in item.variables:
                out.append((kind, str(dv.variable.name), t, getattr(item.init, "value", None)))
    return out


# --- building an instance ---------------------------------------------------------------------
def _acopy_struct(dst: Any, src: Any) -> None:
    ctypes.memmove(ctypes.addressof(dst), ctypes.addressof(src), ctypes.sizeof(dst))


_HELPERS["_acopy_struct"] = _acopy_struct


class StInstance:
    """One translated FB with its GVLs: :meth:`cycle` is one call of the FB.

    ``vars``: the FB's variables (a ctypes structure: inputs, outputs, internals); ``gvl[name]``:
    the global variable lists (ctypes structures, the memory the ADS symbols serve);
    ``python_source``: the generated code.
    """

    def __init__(
        self,
        impl: Any,
        vars_: Any,
        gvl: dict[str, Any],
        source: str,
        filename: str,
        line_map: dict[int, int],
        st_path: Path,
    ) -> None:
        self._impl = impl
        self.vars = vars_
        self.gvl = gvl
        self.python_source = source
        self._filename = filename
        self._line_map = line_map
        self._st_path = st_path

    def cycle(self) -> None:
        try:
            self._impl()
        except StRuntimeError:
            raise
        except Exception as exc:
            raise StRuntimeError(f"{self._locate(exc)}: {type(exc).__name__}: {exc}") from exc

    def _locate(self, exc: BaseException) -> str:
        for frame in reversed(traceback.extract_tb(exc.__traceback__)):
            if frame.filename == self._filename and frame.lineno is not None:
                line = self._line_map.get(frame.lineno)
                if line is not None:
                    return f"{self._st_path.name} line {line}"
        return self._st_path.name


def _check_binding(itf: ItfT, obj: Any, var: str) -> None:
    for mname, meth in itf.methods.items():
        fn = getattr(obj, mname, None)
        if not callable(fn):
            raise StTranslationError(
                f"{var}: {type(obj).__name__} does not implement {itf.name}.{mname}"
            )
        params = inspect.signature(fn).parameters
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            continue
        missing = [n for n, _ in meth.inputs if n not in params]
        if missing:
            raise StTranslationError(
                f"{var}: {type(obj).__name__}.{mname} lacks the inputs {missing} of {itf.name}"
            )


def build(
    src: Sources,
    fb: str,
    bindings: Mapping[str, Any],
    constants: Mapping[str, Any] | None = None,
) -> StInstance:
    """Translate ``fb`` (and its methods) into Python once, bind its interface variables to the
    Python objects of ``bindings``; ``constants``: ``{"GVL.NAME": value}`` overrides of GVL
    constants (as if the PLC were compiled with them)."""
    for key in constants or {}:
        g, _, n = key.partition(".")
        if n not in src.constants.get(g, {}):
            raise ConfigError(f"constants: {key} is no constant of the project")
    if fb not in src.pous or not isinstance(src.pous[fb].decl, tf.FunctionBlock):
        raise ConfigError(f"{fb}: no such function block in the project")
    pou = src.pous[fb]
    if pou.decl.extends is not None:
        raise _unsupported(pou.decl, pou.path, "EXTENDS")
    blocks = _var_blocks(src, pou.decl.declarations, pou.path)
    fb_vars = {n: t for _, n, t, _ in blocks}
    tr = _Translator(src, pou.path, fb_vars, pou.methods, constants)
    fields = [(n, ctype_of(t)) for _, n, t, _ in blocks if not isinstance(t, ItfT)]
    vars_ctype = type(f"{fb}_vars", (ctypes.Structure,), {"_fields_": fields})
    method_types: dict[str, Any] = {}
    itf_vars = [n for _, n, t, _ in blocks if isinstance(t, ItfT)]
    for n in itf_vars:
        t = fb_vars[n]
        assert isinstance(t, ItfT)
        if n not in bindings:
            raise StTranslationError(f"{fb}.{n}: {t.name} needs a Python implementation")
        full = src.types[t.name]
        assert isinstance(full, ItfT)
        _check_binding(full, bindings[n], n)

    tr.emit(0, "class Impl:")
    tr.emit(1, "def __init__(self, v, bindings):")
    tr.emit(2, "self.v = v")
    for n in itf_vars:
        tr.emit(2, f"self.{n} = bindings[{n!r}]")
    # the FB's initial values (at PLC start)
    tr.emit(2, "self.init()")
    tr.emit(1, "def init(self):")
    tr.emit(2, "v = self.v")
    for _, n, t, init in blocks:
        if init is not None:
            _statement_init(tr, f"v.{n}", t, init, 2)
    tr.emit(2, "pass")
    tr.emit(1, "def __call__(self):")
    tr.emit(2, "v = self.v")
    tr.block(pou.body, 2)
    for mname, (m, body) in pou.methods.items():
        mblocks = _var_blocks(src, m.declarations, pou.path)
        ret = _spec_type(src, m.return_type, pou.path) if m.return_type else None
        mfields = [(n, ctype_of(t)) for _, n, t, _ in mblocks]
        if ret is not None:
            mfields.append((mname, ctype_of(ret)))
        method_types[mname] = type(f"{fb}_{mname}", (ctypes.Structure,), {"_fields_": mfields})
        ins = [n for k, n, _, _ in mblocks if k == "input"]
        args = "".join(f", {n}=None" for n in ins)
        tr.emit(1, f"def {mname}(self{args}):", m)
        tr.emit(2, "v = self.v")
        tr.emit(2, f"m = _M_{mname}()")
        for n in ins:
            t = dict((n2, t2) for _, n2, t2, _ in mblocks)[n]
            store = f"_acopy(m.{n}, {n})" if isinstance(t, ArrayT) else f"m.{n} = {n}"
            tr.emit(2, f"if {n} is not None: {store}")
        tr.scope = _Scope({n: t for _, n, t, _ in mblocks}, fb_vars, mname if ret else None)
        if ret is not None:
            tr.scope.method_vars[mname] = ret
        for _, n, t, init in mblocks:
            if init is not None:
                _statement_init(tr, f"m.{n}", t, init, 2)
        tr.block(body, 2)
        outs = [n for k, n, _, _ in mblocks if k == "output"]
        if outs:
            raise _unsupported(m, pou.path, "VAR_OUTPUT of the FB's own methods")
        tr.emit(2, f"return m.{mname}" if ret is not None else "return None")
        tr.scope = _Scope({}, fb_vars)

    source = "\n".join(tr.lines) + "\n"
    filename = f"<st:{pou.path.name}>"
    ns = tr.namespace()
    gvl: dict[str, Any] = {}
    for gname, gvars in src.gvl_vars.items():
        gtype = type(
            gname, (ctypes.Structure,), {"_fields_": [(n, ctype_of(t)) for n, t, _ in gvars]}
        )
        g = gtype()
        gvl[gname] = g
        ns[f"G_{gname}"] = g
    for mname, mt in method_types.items():
        ns[f"_M_{mname}"] = mt
    code = compile(source, filename, "exec")
    exec(code, ns)  # noqa: S102 - code generated from the parsed ST
    # GVL initial values (e.g. nInterfaceVersion := GVL_CableRefParams.INTERFACE_VERSION)
    for gname, gvars in src.gvl_vars.items():
        for n, t, init in gvars:
            if init is not None:
                gtr = _Translator(src, pou.path, {}, {}, constants)
                _statement_init(gtr, f"G_{gname}.{n}", t, init, 0)
                exec(compile("\n".join(gtr.lines), f"<st:{gname}>", "exec"), ns)  # noqa: S102
    v = vars_ctype()
    for name, expr in tr.prebound.items():  # inner views first: insertion order
        ns[name] = eval(expr, ns, {"v": v})  # noqa: S307 - generated from the parsed ST
    impl = ns["Impl"](v, dict(bindings))
    return StInstance(impl, v, gvl, source, filename, tr.line_map, pou.path)


def _statement_init(self: _Translator, target: str, t: StType, init: Any, ind: int) -> None:
    if isinstance(init, tf.ArrayInitialization):
        if not isinstance(t, ArrayT) or len(t.dims) != 1:
            raise _unsupported(init, self.path, "array initialisers of 1-D arrays only")
        parts = []
        for el in init.elements:
            code, _ = self.expr(el.element)
            count = _int_literal(el.count) if el.count is not None else 1
            parts.append(f"[{code}] * {count}")
        self.emit(ind, f"_acopy({target}, {' + '.join(parts)})", init)
        return
    if isinstance(t, ArrayT | StructT):
        raise _unsupported(init, self.path, "this initialiser")
    code, tv = self.expr(init)
    self._check_assign(init, t, tv)
    self.emit(ind, f"{target} = {code}", init)


__all__ = [
    "ArrayT",
    "EnumT",
    "ItfT",
    "StInstance",
    "StRuntimeError",
    "StTranslationError",
    "StructT",
    "Sources",
    "build",
    "ctype_of",
    "load_sources",
]

if __name__ == "__main__":  # print the generated Python of the shipped bridge FB

    class _Null:
        def __getattr__(self, name: str) -> Any:
            return lambda **kw: None

    s = load_sources(default_project())
    itf_t = s.types["I_CableRefCnc"]
    assert isinstance(itf_t, ItfT)
    stub = type("Stub", (), {m: (lambda self, **kw: None) for m in itf_t.methods})()
    sys.stdout.write(build(s, "FB_CableRefBridge", {"ipCnc": stub}).python_source)
