"""Expressions of the Structured Text as Python source: names (variables, GVLs, constants,
enums), operators, calls (the FB's methods, interface methods, standard functions), with their
ST types; and the types of declarations (a type specification, a POU's VAR blocks, the constant
expressions of array bounds and GVL constants), which need the expressions."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeAlias

from blark import transform as tf

from cableref.plc.st.runtime import HELPERS
from cableref.plc.st.stdfbs import STD_FBS, std_fb_inputs, std_fb_outputs
from cableref.plc.st.types import (
    INT_LIT,
    INT_TYPES,
    REAL_LIT,
    REAL_TYPES,
    ArrayT,
    EnumT,
    ItfT,
    MethodParts,
    Node,
    Sources,
    StructT,
    StType,
    base_type,
    int_literal,
    is_int,
    is_real,
    is_unsigned,
    type_name,
    unsupported,
    where,
    wider,
)

#: A declared variable: its block's kind (``input``, ``output``, ``var``), name, type, init.
VarDecl: TypeAlias = tuple[str, str, StType, Node | None]

_VAR_KINDS = {
    tf.InputDeclarations: "input",
    tf.OutputDeclarations: "output",
    tf.VariableDeclarations: "var",
}


def spec_type(src: Sources, init: Node, path: Path) -> StType:
    """The type of a declaration's initialisation (TypeInitialization, ArrayTypeInitialization)."""
    spec = getattr(init, "spec", init)
    if isinstance(spec, tf.ArraySpecification):
        dims = []
        for sr in spec.subranges:
            if not isinstance(sr, tf.PartialSubrange):
                raise unsupported(spec, path, "arrays need fixed bounds")
            lo = const_eval(src, sr.start, "DINT", path)
            hi = const_eval(src, sr.stop, "DINT", path)
            dims.append((int(lo), int(hi)))
        elem = spec.type
        ename = getattr(elem, "type_name", None) or getattr(elem, "type", None)
        if getattr(elem, "indirection", None):
            raise unsupported(spec, path, "pointers and references")
        return ArrayT(tuple(dims), named_type(src, str(ename), spec, path))
    if isinstance(spec, tf.SimpleSpecification):
        return named_type(src, str(spec.type), spec, path)
    if isinstance(spec, tf.DataType):
        return named_type(src, str(spec.type_name), spec, path)
    raise unsupported(spec, path, "declaration type")


def named_type(src: Sources, name: str, node: Node, path: Path) -> StType:
    if name in INT_TYPES or name in REAL_TYPES or name == "BOOL":
        return name
    if name in src.types:
        return src.types[name]
    if name in STD_FBS:
        return STD_FBS[name]
    if name in src.pous and src.pous[name].is_interface:
        return ItfT(name, {})  # completed once every interface is read
    raise unsupported(node, path, f"unknown type {name}")


def var_blocks(src: Sources, blocks: list[Node], path: Path) -> list[VarDecl]:
    """[(kind, name, type, init)] of a POU's declaration blocks (input, output, var)."""
    out = []
    for b in blocks:
        kind = _VAR_KINDS.get(type(b))
        if kind is None:
            raise unsupported(b, path, "this kind of VAR block")
        if getattr(b, "attrs", None):
            raise unsupported(b, path, f"VAR attributes {b.attrs}")
        for item in b.items:
            if not isinstance(
                item, tf.VariableOneInitDeclaration | tf.ArrayVariableInitDeclaration
            ):
                raise unsupported(item, path, "this kind of declaration")
            t = spec_type(src, item.init, path)
            for dv in item.variables:
                out.append((kind, str(dv.variable.name), t, getattr(item.init, "value", None)))
    return out


def const_eval(src: Sources, expr: Node | None, t: StType, path: Path) -> bool | int | float:
    """The value of a constant expression of type ``t`` (its default when ``expr`` is None)."""
    if expr is None:
        return 0.0 if is_real(t) else (False if t == "BOOL" else 0)
    tr = ExprTranslator(src, path, {}, {}, None)
    code, _ = tr.expr(expr)
    value = eval(code, tr.namespace())  # noqa: S307 - code generated from the parsed ST
    assert isinstance(value, bool | int | float)
    return value


#: A translated expression: its Python source and its ST type.
Code: TypeAlias = tuple[str, StType]
#: A constant's value as given by ``constants`` overrides (``{"GVL.NAME": value}``).
ConstantOverrides: TypeAlias = Mapping[str, bool | int | float]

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
_COMPARISONS = ("=", "<>", "<", ">", "<=", ">=")
_LOGIC = {"AND": "&", "OR": "|", "XOR": "^", "&": "&"}
_CONVERTIBLE = set(INT_TYPES) | set(REAL_TYPES) | {"BOOL"}


@dataclass
class Scope:
    """Where names resolve: the method's own variables (``m``), the FB's (``v``)."""

    method_vars: dict[str, StType]
    fb_vars: dict[str, StType]
    return_name: str | None = None
    #: what RETURN returns (a method with outputs: its result and its outputs), if not the result
    return_code: str | None = None


def _element_text(el: Node) -> str:
    """``.field`` or ``[i, j]`` as written in the ST."""
    if isinstance(el, tf.SubscriptList):
        return "[" + ", ".join(str(s) for s in el.subscripts) + "]"
    return f".{el.field.name}"


def _plain(code: str) -> bool:
    """Whether ``code`` is a dotted name (no call, no subscript)."""
    return code.replace(".", "").replace("_", "").isalnum()


class ExprTranslator:
    """Expressions of one FB (``fb_vars``, ``fb_methods``) of ``path`` as Python source."""

    def __init__(
        self,
        src: Sources,
        path: Path,
        fb_vars: dict[str, StType],
        fb_methods: dict[str, MethodParts],
        constants_override: ConstantOverrides | None,
    ) -> None:
        self.src = src
        self.path = path
        self.fb_vars = fb_vars
        self.fb_methods = fb_methods
        self.scope = Scope({}, fb_vars)
        #: the FB's properties (name -> (type, has a Get, has a Set)) and actions
        self.fb_props: dict[str, tuple[StType, bool, bool]] = {}
        self.fb_actions: set[str] = set()
        self.const_override = dict(constants_override or {})
        # name -> expression: structures and arrays of the GVLs and of the FB live at fixed
        # addresses, so their ctypes views are made once, not at every access in every cycle
        self.prebound: dict[str, str] = {}

    def namespace(self) -> dict[str, Any]:
        """The globals the generated code runs in (before the GVLs and views are added)."""
        return dict(HELPERS)

    # -- names and types
    def _const(self, gvl: str, name: str) -> Code:
        t, value = self.src.constants[gvl][name]
        return repr(self.const_override.get(f"{gvl}.{name}", value)), t

    def where(self, node: Node) -> str:
        return where(node, self.path)

    def variable(self, node: Node) -> Code:
        """An lvalue or rvalue: ``x``, ``a.b[i, j].c``, ``THIS^.x``, ``E_Enum.MEMBER``."""
        if isinstance(node, tf.SimpleVariable):
            if node.dereferenced:
                raise unsupported(node, self.path, "pointer dereference")
            return self._name(str(node.name), node)
        if not isinstance(node, tf.MultiElementVariable):
            raise unsupported(node, self.path)
        head = str(node.name.name)
        elements = list(node.elements)
        if head == "THIS" and (node.name.dereferenced or node.dereferenced):
            code, t = self._this_field(node, elements.pop(0))
        elif head in self.src.constants and elements and isinstance(elements[0], tf.FieldSelector):
            if len(elements) > 1:
                raise unsupported(node, self.path, "a field of a constant")
            cname = str(elements[0].field.name)
            if cname not in self.src.constants[head]:
                raise unsupported(node, self.path, f"{head} has no constant {cname}")
            return self._const(head, cname)
        elif head in self.src.gvl_vars:
            code, t = self._gvl_var(node, head, elements.pop(0))
        elif head in self.src.types and isinstance(self.src.types[head], EnumT):
            return self._enum_member(node, head, elements)
        else:
            code, t = self._name(head, node.name)
        # the ST name of what is selected from (named by an index error): head, what was used
        text = head + ("^" if head == "THIS" else "")
        for el in list(node.elements)[: len(node.elements) - len(elements)]:
            text += _element_text(el)
        for el in elements:
            code, t = self._select(node, el, code, t, text)
            text += _element_text(el)
        return code, t

    def _this_field(self, node: Node, first: Node) -> Code:
        if not isinstance(first, tf.FieldSelector):
            raise unsupported(node, self.path, "THIS^ without a field")
        fname = str(first.field.name)
        if fname in self.fb_props and fname not in self.fb_vars:
            return self._property_get(fname, node)
        if fname not in self.fb_vars:
            raise unsupported(node, self.path, f"THIS^.{fname}: no such FB variable")
        return self._fb_var(fname)

    def _gvl_var(self, node: Node, gvl: str, first: Node) -> Code:
        if not isinstance(first, tf.FieldSelector):
            raise unsupported(node, self.path)
        fname = str(first.field.name)
        gtypes = {n: vt for n, vt, _ in self.src.gvl_vars[gvl]}
        if fname not in gtypes:
            raise unsupported(node, self.path, f"{gvl} has no variable {fname}")
        t = gtypes[fname]
        return self._bind(f"G_{gvl}.{fname}", t), t

    def _enum_member(self, node: Node, name: str, elements: list[Node]) -> Code:
        enum = self.src.types[name]
        assert isinstance(enum, EnumT)
        if len(elements) != 1 or not isinstance(elements[0], tf.FieldSelector):
            raise unsupported(node, self.path, "enum member")
        member = str(elements[0].field.name)
        values = dict(enum.values)
        if member not in values:
            raise unsupported(node, self.path, f"{name} has no member {member}")
        return repr(values[member]), enum

    def _select(self, node: Node, el: Node, code: str, t: StType, text: str = "") -> Code:
        """``code.field`` or ``code[i, j]`` of a value of type ``t``."""
        if isinstance(el, tf.FieldSelector):
            if el.dereferenced:
                raise unsupported(node, self.path, "pointer dereference")
            fname = str(el.field.name)
            if not isinstance(t, StructT):
                raise unsupported(node, self.path, f".{fname} of a non-structure")
            ftypes = dict(t.fields)
            if fname not in ftypes:
                raise unsupported(node, self.path, f"{t.name} has no field {fname}")
            return self._bind(f"{code}.{fname}", ftypes[fname]), ftypes[fname]
        if not isinstance(el, tf.SubscriptList):
            raise unsupported(node, self.path)
        if not isinstance(t, ArrayT) or len(el.subscripts) != len(t.dims):
            raise unsupported(node, self.path, "subscripts do not match the array")
        at = repr(f"{self.where(node)}: {text or 'an array'}")
        for sub, (lo, hi) in zip(el.subscripts, t.dims, strict=True):
            sc, st = self.expr(sub)
            if not is_int(st):
                raise unsupported(node, self.path, "a non-integer subscript")
            if lo == 0 and _plain(sc):
                # a plain name: checked inline (no call), evaluated twice harmlessly
                ix = f"({sc} if 0 <= {sc} <= {hi} else _ix({sc}, 0, {hi}, {at}))"
            else:
                ix = f"_ix({sc}, {lo}, {hi}, {at})"
            code = f"{code}[{ix}]"
        return code, t.elem

    def _fb_var(self, name: str) -> Code:
        t = self.fb_vars[name]
        if isinstance(t, ItfT):
            return f"self.{name}", t
        return self._bind(f"v.{name}", t), t

    def _bind(self, code: str, t: StType) -> str:
        """A pre-made view for a fixed aggregate (``v.aRing``, ``G_GVL.stStatus``), else code."""
        if not isinstance(t, StructT | ArrayT) or not _plain(code):
            return code
        if not code.startswith(("G_", "v.", "P_")):
            return code
        name = "P_" + code.replace(".", "__")
        self.prebound.setdefault(name, code)
        return name

    def _name(self, name: str, node: Node) -> Code:
        if name in self.scope.method_vars:
            return f"m.{name}", self.scope.method_vars[name]
        if name in self.fb_vars:
            return self._fb_var(name)
        if name in self.fb_props:
            return self._property_get(name, node)
        raise unsupported(node, self.path, f"unknown name {name}")

    def _property_get(self, name: str, node: Node) -> Code:
        t, has_get, _ = self.fb_props[name]
        if not has_get:
            raise unsupported(node, self.path, f"property {name} has no Get")
        return f"self.{name}__get()", t

    def property_target(self, target: Node) -> str | None:
        """The property an assignment's target names (``prop``, ``THIS^.prop``), or None."""
        if isinstance(target, tf.SimpleVariable) and not target.dereferenced:
            name = str(target.name)
            if name in self.scope.method_vars or name in self.fb_vars:
                return None
        elif (
            isinstance(target, tf.MultiElementVariable)
            and str(target.name.name) == "THIS"
            and len(target.elements) == 1
            and isinstance(target.elements[0], tf.FieldSelector)
        ):
            name = str(target.elements[0].field.name)
            if name in self.fb_vars:
                return None
        else:
            return None
        if name not in self.fb_props:
            return None
        if not self.fb_props[name][2]:
            raise unsupported(target, self.path, f"property {name} has no Set")
        return name

    # -- expressions
    def expr(self, e: Node) -> Code:
        if isinstance(e, tf.Integer | tf.Real | tf.Boolean | tf.Duration):
            return self._literal(e)
        if isinstance(e, tf.SimpleVariable | tf.MultiElementVariable):
            return self.variable(e)
        if isinstance(e, tf.EnumeratedValue):
            tname, member = str(e.type_name or ""), str(e.name)
            if not tname and "." in member:
                tname, member = member.split(".", 1)
            enum = self.src.types.get(tname)
            if not isinstance(enum, EnumT) or member not in dict(enum.values):
                raise unsupported(e, self.path, f"unknown enum member {tname}.{member}")
            return repr(dict(enum.values)[member]), enum
        if isinstance(e, tf.ParenthesizedExpression):
            code, t = self.expr(e.expr)
            return f"({code})", t
        if isinstance(e, tf.UnaryOperation):
            return self._unary(e)
        if isinstance(e, tf.BinaryOperation):
            return self._binary(e)
        if isinstance(e, tf.FunctionCall):
            return self.call(e, statement=False)
        raise unsupported(e, self.path)

    def _literal(self, e: Node) -> Code:
        if isinstance(e, tf.Duration):
            if e.negative:
                raise unsupported(e, self.path, "a negative TIME")
            ms = 0.0
            for part, scale in (
                (e.days, 86_400_000),
                (e.hours, 3_600_000),
                (e.minutes, 60_000),
                (e.seconds, 1000),
                (e.milliseconds, 1),
            ):
                if part is not None:
                    ms += float(str(part).replace("_", "")) * scale
            return repr(int(ms)), "TIME"
        if isinstance(e, tf.Integer):
            tn = str(e.type_name) if e.type_name else ""
            return repr(int_literal(e)), tn if tn in INT_TYPES else INT_LIT
        if isinstance(e, tf.Real):
            return repr(float(str(e.value).replace("_", ""))), REAL_LIT
        return ("True" if str(e.value).upper() in ("TRUE", "1") else "False"), "BOOL"

    def _unary(self, e: Node) -> Code:
        code, t = self.expr(e.expr)
        op = str(e.op).upper()
        if op == "NOT":
            b = base_type(t)
            if t == "BOOL":
                return f"(not {code})", "BOOL"
            if is_int(t) and isinstance(b, str) and b in INT_TYPES:
                bits, signed, _ = INT_TYPES[b]
                return f"_wrap(~{code}, {bits}, {signed})", t
            raise unsupported(e, self.path, "NOT of this type")
        if op == "-":
            return f"(-{code})", t
        if op == "+":
            return code, t
        raise unsupported(e, self.path, f"operator {op}")

    def _binary(self, e: Node) -> Code:
        a, ta = self.expr(e.left)
        b, tb = self.expr(e.right)
        op = str(e.op).upper()
        if op in _LOGIC:
            if ta == "BOOL" and tb == "BOOL":
                return f"(bool({a}) {_LOGIC[op]} bool({b}))", "BOOL"
            if is_int(ta) and is_int(tb):
                return f"({a} {_LOGIC[op]} {b})", wider(ta, tb)
            raise unsupported(e, self.path, f"{op} of {type_name(ta)} and {type_name(tb)}")
        if op in ("AND_THEN", "OR_ELSE"):
            py = "and" if op == "AND_THEN" else "or"
            return f"({a} {py} {b})", "BOOL"
        numeric = (is_int(ta) or is_real(ta)) and (is_int(tb) or is_real(tb))
        if op in _BINOPS:
            ok = numeric
            if op in ("=", "<>"):
                ok = numeric or (ta == tb == "BOOL") or (base_type(ta) == base_type(tb))
            if not ok:
                raise unsupported(e, self.path, f"{op} of {type_name(ta)} and {type_name(tb)}")
            t: StType = "BOOL" if op in _COMPARISONS else wider(ta, tb)
            return f"({a} {_BINOPS[op]} {b})", t
        if op == "/" and (is_real(ta) or is_real(tb)):
            return f"({a} / {b})", wider(ta, tb)
        if op == "/" and numeric:
            return f"_idiv({a}, {b})", wider(ta, tb)
        if op == "MOD" and is_int(ta) and is_int(tb):
            if is_unsigned(ta) and is_unsigned(tb):
                return f"({a} % {b})", wider(ta, tb)
            return f"_imod({a}, {b})", wider(ta, tb)
        raise unsupported(e, self.path, f"operator {op} on {type_name(ta)}, {type_name(tb)}")

    # -- calls
    def call(self, e: Node, statement: bool) -> Code:
        name = e.name
        if isinstance(name, tf.SimpleVariable) and not e.dereferenced:
            fname = str(name.name)
            if fname in self.fb_methods:
                return self._method_call(e, fname)
            if fname in self.fb_actions:
                if list(e.parameters):
                    raise unsupported(e, self.path, f"arguments to the action {fname}")
                return f"self.{fname}()", "VOID"
            if fname not in self.fb_vars and fname not in self.scope.method_vars:
                if not statement:
                    return self._std_call(e, fname)
                raise unsupported(e, self.path, f"call of {fname}, neither a method nor an FB")
        if (
            isinstance(name, tf.MultiElementVariable)
            and len(name.elements) == 1
            and isinstance(name.elements[0], tf.FieldSelector)
        ):
            obj, t = self.variable(name.name)
            if isinstance(t, ItfT):
                return self._itf_call(e, obj, t, str(name.elements[0].field.name))
        if isinstance(name, tf.SimpleVariable | tf.MultiElementVariable) and not e.dereferenced:
            code, t = self.variable(name)
            if isinstance(t, StructT) and t.std_fb is not None:
                if not statement:
                    raise unsupported(e, self.path, f"the call of the FB {t.name} in an expression")
                return self._std_fb_call(e, code, t.std_fb)
        raise unsupported(e, self.path, "call of something other than a method, an action or FB")

    def _std_fb_call(self, e: Node, code: str, fb: str) -> Code:
        """``tonA(IN := x, PT := T#5MS, Q => b)``: the inputs given, one run, the outputs."""
        ins, outs = self._params(e)
        args = []
        for n, val in ins:
            if n not in std_fb_inputs(fb):
                raise unsupported(e, self.path, f"{fb} has no input {n}")
            c, tv = self.expr(val)
            want = dict(STD_FBS[fb].fields)[n]
            if (want == "BOOL") != (tv == "BOOL") or is_real(tv):
                raise unsupported(e, self.path, f"{fb}.{n} is {want}, not {type_name(tv)}")
            args.append(f", {n}={c}")
        by_name = dict(outs)
        unknown = set(by_name) - set(std_fb_outputs(fb))
        if unknown:
            raise unsupported(e, self.path, f"{fb} has no output {sorted(unknown)}")
        setters = [
            self._setter(by_name[o]) if o in by_name else "(lambda x: None)"
            for o in std_fb_outputs(fb)
        ]
        call = f"_fb_{fb}({code}, _clock[0]{''.join(args)})"
        if not by_name:
            return call, "VOID"
        return f"_co({call}, {', '.join(setters)})", "VOID"

    def _params(self, e: Node) -> tuple[list[tuple[str, Node]], list[tuple[str, Node]]]:
        ins, outs = [], []
        for p in e.parameters:
            if isinstance(p, tf.OutputParameterAssignment):
                if p.inverted:
                    raise unsupported(e, self.path, "inverted output (=> NOT)")
                outs.append((str(p.name.name), p.value))
            elif p.name is None:
                raise unsupported(e, self.path, "positional arguments to a method")
            else:
                ins.append((str(p.name.name), p.value))
        return ins, outs

    def _setter(self, target: Node) -> str:
        """A Python callable storing its argument into ``target`` (an ``=>`` output)."""
        code, t = self.variable(target)
        if code.startswith("self."):
            raise unsupported(target, self.path, "a property or interface as an output")
        if isinstance(t, ArrayT):
            return f"(lambda x: _acopy({code}, x))"
        if isinstance(t, StructT | ItfT):
            raise unsupported(target, self.path, "a structure or interface output")
        obj, _, last = code.rpartition(".")
        if code.endswith("]"):
            # a[i] -> a.__setitem__(i, x)
            depth = 0
            for k in range(len(code) - 1, -1, -1):
                depth += {"]": 1, "[": -1}.get(code[k], 0)
                if depth == 0:
                    return f"(lambda x: {code[:k]}.__setitem__({code[k + 1 : -1]}, x))"
        return f"(lambda x: setattr({obj}, {last!r}, x))"

    def _method_call(self, e: Node, fname: str) -> Code:
        m, _ = self.fb_methods[fname]
        blocks = var_blocks(self.src, m.declarations, self.path)
        inputs = {n: t for k, n, t, _ in blocks if k == "input"}
        order = [n for k, n, _, _ in blocks if k == "output"]
        ins, outs = self._params(e)
        args = []
        for n, val in ins:
            if n not in inputs:
                raise unsupported(e, self.path, f"{fname} has no input {n}")
            code, _ = self.expr(val)
            args.append(f"{n}={code}")
        call = f"self.{fname}({', '.join(args)})"
        ret = spec_type(self.src, m.return_type, self.path) if m.return_type else None
        if order:
            # the method returns (result, every output in declaration order)
            by_name = dict(outs)
            unknown = sorted(set(by_name) - set(order))
            if unknown:
                raise unsupported(e, self.path, f"{fname} has no output {unknown}")
            setters = [
                self._setter(by_name[n]) if n in by_name else "(lambda x: None)" for n in order
            ]
            call = f"_co({call}, {', '.join(setters)})"
        return call, ret if ret is not None else "VOID"

    def _itf_call(self, e: Node, obj: str, itf: ItfT, mname: str) -> Code:
        full = self.src.types[itf.name]
        assert isinstance(full, ItfT)
        if mname not in full.methods:
            raise unsupported(e, self.path, f"{itf.name} has no method {mname}")
        meth = full.methods[mname]
        ins, outs = self._params(e)
        inputs = dict(meth.inputs)
        args = []
        for n, val in ins:
            if n not in inputs:
                raise unsupported(e, self.path, f"{itf.name}.{mname} has no input {n}")
            code, t = self.expr(val)
            args.append(f"{n}={'list(' + code + ')' if isinstance(t, ArrayT) else code}")
        call = f"{obj}.{mname}({', '.join(args)})"
        if meth.outputs:
            by_name = dict(outs)
            unknown = set(by_name) - {n for n, _ in meth.outputs}
            if unknown:
                raise unsupported(e, self.path, f"{itf.name}.{mname} has no output {unknown}")
            # Python returns every output, in declaration order
            setters = [
                self._setter(by_name[n]) if n in by_name else "(lambda x: None)"
                for n, _ in meth.outputs
            ]
            call = f"_co({call}, {', '.join(setters)})"
        return call, meth.returns if meth.returns is not None else "VOID"

    def _std_call(self, e: Node, fname: str) -> Code:
        args = [self.expr(a) for a in self._positional(e)]
        up = fname.upper()
        conv = self._conversion(up, args)
        if conv is not None:
            return conv
        std = _STANDARD.get((up, len(args) if up not in ("MIN", "MAX") else 2))
        if std is None or len(args) < 2 and up in ("MIN", "MAX"):
            raise unsupported(e, self.path, f"function {fname}")
        return std(args)

    @staticmethod
    def _conversion(up: str, args: list[Code]) -> Code | None:
        """``<type>_TO_<type>(x)``, or None for any other call."""
        a, sep, b = up.partition("_TO_")
        if not sep or a not in _CONVERTIBLE or b not in _CONVERTIBLE or len(args) != 1:
            return None
        ((x, _),) = args
        if b in REAL_TYPES:
            return f"float({x})", b
        if b == "BOOL":
            return f"({x} != 0)", "BOOL"
        bits, signed, _ = INT_TYPES[b]
        if a in REAL_TYPES:
            return f"_wrap(_round({x}), {bits}, {signed})", b
        return f"_wrap(int({x}), {bits}, {signed})", b

    def _positional(self, e: Node) -> list[Node]:
        ins = []
        for p in e.parameters:
            if not isinstance(p, tf.InputParameterAssignment) or p.name is not None:
                raise unsupported(e, self.path, "named or output arguments to a function")
            ins.append(p.value)
        return ins


def _min_max(name: str) -> Callable[[list[Code]], Code]:
    def translate(args: list[Code]) -> Code:
        t = args[0][1]
        for _, ti in args[1:]:
            t = wider(t, ti)
        return f"{name}({', '.join(c for c, _ in args)})", t

    return translate


def _limit(args: list[Code]) -> Code:
    (lo, t1), (x, t2), (hi, t3) = args
    return f"min(max({x}, {lo}), {hi})", wider(wider(t1, t2), t3)


def _sel(args: list[Code]) -> Code:
    (g, _), (a0, t0), (a1, t1) = args
    return f"({a1} if {g} else {a0})", wider(t0, t1)


#: The standard functions by (name, number of arguments; MIN and MAX: 2 for any number >= 2).
_STANDARD: dict[tuple[str, int], Callable[[list[Code]], Code]] = {
    ("MIN", 2): _min_max("min"),
    ("MAX", 2): _min_max("max"),
    ("ABS", 1): lambda args: (f"abs({args[0][0]})", args[0][1]),
    ("SQRT", 1): lambda args: (f"_sqrt({args[0][0]})", "LREAL"),
    ("TRUNC", 1): lambda args: (f"_trunc({args[0][0]})", "DINT"),
    ("LIMIT", 3): _limit,
    ("SEL", 3): _sel,
}
