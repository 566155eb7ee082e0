"""One function block of the project, translated into Python **once** and compiled:
:func:`build` returns an :class:`StInstance` whose :meth:`~StInstance.cycle` runs one call of
the FB. The GVLs are ``ctypes`` memory: the simulated PLC serves exactly those bytes over ADS."""

from __future__ import annotations

import ctypes
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from blark import transform as tf

from cableref.base.errors import ConfigError
from cableref.plc.st.binding import check_binding
from cableref.plc.st.expressions import ConstantOverrides, Scope, VarDecl, spec_type, var_blocks
from cableref.plc.st.translator import Translator
from cableref.plc.st.types import (
    ArrayT,
    CType,
    ItfT,
    Node,
    Pou,
    Sources,
    StRuntimeError,
    StTranslationError,
    StType,
    ctype_of,
    unsupported,
)


class StInstance:
    """One translated FB with its GVLs: :meth:`cycle` is one call of the FB.

    ``vars``: the FB's variables (a ctypes structure: inputs, outputs, internals); ``gvl[name]``:
    the global variable lists (ctypes structures, the memory the ADS symbols serve);
    ``python_source``: the generated code.
    """

    def __init__(
        self,
        impl: Callable[[], None],
        vars_: ctypes.Structure,
        gvl: dict[str, ctypes.Structure],
        source: str,
        filename: str,
        line_map: dict[int, int],
        st_path: Path,
        clock: list[int] | None = None,
        line_text: dict[int, str] | None = None,
        cycle_ms: int = 1,
    ) -> None:
        self._impl = impl
        self.vars = vars_
        self.gvl = gvl
        self.python_source = source
        self._filename = filename
        self._line_map = line_map
        self._st_path = st_path
        #: the task's time (ms, ``TIME()``: the start of the current cycle) the timers read
        self.clock = clock if clock is not None else [0]
        self._line_text = line_text or {}
        self.cycle_ms = int(cycle_ms)

    def cycle(self) -> None:
        try:
            self._impl()
        except StRuntimeError:
            raise
        except Exception as exc:
            raise StRuntimeError(f"{self._locate(exc)}: {type(exc).__name__}: {exc}") from exc
        finally:
            self.clock[0] = (self.clock[0] + self.cycle_ms) & 0xFFFFFFFF

    def _locate(self, exc: BaseException) -> str:
        for frame in reversed(traceback.extract_tb(exc.__traceback__)):
            if frame.filename == self._filename and frame.lineno is not None:
                line = self._line_map.get(frame.lineno)
                if line is not None:
                    text = self._line_text.get(line)
                    shown = f" (`{text}`)" if text else ""
                    return f"{self._st_path.name} line {line}{shown}"
        return self._st_path.name


def _checked_fb(src: Sources, fb: str, constants: ConstantOverrides | None) -> Pou:
    for key in constants or {}:
        g, _, n = key.partition(".")
        if n not in src.constants.get(g, {}):
            raise ConfigError(f"constants: {key} is no constant of the project")
    pou = src.pous.get(fb)
    if pou is None or not isinstance(pou.decl, tf.FunctionBlock):
        raise ConfigError(f"{fb}: no such function block in the project")
    if pou.decl.extends is not None:
        raise unsupported(pou.decl, pou.path, "EXTENDS")
    return pou


def _interface_vars(
    src: Sources, fb: str, blocks: list[VarDecl], bindings: Mapping[str, object]
) -> list[str]:
    """The FB's interface variables, each bound to a Python object that implements it."""
    names = []
    for _, n, t, _ in blocks:
        if not isinstance(t, ItfT):
            continue
        if n not in bindings:
            raise StTranslationError(f"{fb}.{n}: {t.name} needs a Python implementation")
        full = src.types[t.name]
        assert isinstance(full, ItfT)
        check_binding(full, bindings[n], n)
        names.append(n)
    return names


def _emit_class(tr: Translator, pou: Pou, blocks: list[VarDecl], itf_vars: list[str]) -> None:
    """``class Impl``: the FB's variables, its initial values and its body (``__call__``)."""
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
            tr.init_statement(f"v.{n}", t, init, 2)
    tr.emit(2, "pass")
    tr.emit(1, "def __call__(self):")
    tr.emit(2, "v = self.v")
    tr.block(pou.body, 2)


def _emit_method(tr: Translator, pou: Pou, mname: str, m: Node, body: Node | None) -> CType:
    """One method of the FB (its variables in a structure ``m`` of its own): its ctypes type."""
    mblocks = var_blocks(tr.src, m.declarations, pou.path)
    ret = spec_type(tr.src, m.return_type, pou.path) if m.return_type else None
    mfields = [(n, ctype_of(t)) for _, n, t, _ in mblocks]
    if ret is not None:
        mfields.append((mname, ctype_of(ret)))
    mtype = type(f"{pou.name}_{mname}", (ctypes.Structure,), {"_fields_": mfields})
    types = {n: t for _, n, t, _ in mblocks}
    ins = [n for k, n, _, _ in mblocks if k == "input"]
    args = "".join(f", {n}=None" for n in ins)
    tr.emit(1, f"def {mname}(self{args}):", m)
    tr.emit(2, "v = self.v")
    tr.emit(2, f"m = _M_{mname}()")
    for n in ins:
        store = f"_acopy(m.{n}, {n})" if isinstance(types[n], ArrayT) else f"m.{n} = {n}"
        tr.emit(2, f"if {n} is not None: {store}")
    tr.reset_scope(Scope(dict(types), tr.fb_vars, mname if ret else None))
    if ret is not None:
        tr.scope.method_vars[mname] = ret
    for _, n, t, init in mblocks:
        if init is not None:
            tr.init_statement(f"m.{n}", t, init, 2)
    outs = [n for k, n, _, _ in mblocks if k == "output"]
    result = f"m.{mname}" if ret is not None else "None"
    if outs:  # (result, every output): what a call with => outputs takes apart
        result = f"({result}, {', '.join(f'm.{n}' for n in outs)})"
    tr.scope.return_code = result
    tr.block(body, 2)
    tr.emit(2, f"return {result}")
    tr.reset_scope()
    return mtype


def _emit_action(tr: Translator, aname: str, body: Node) -> None:
    """An action: a method without variables of its own, in the FB's scope."""
    tr.emit(1, f"def {aname}(self):", body)
    tr.emit(2, "v = self.v")
    tr.reset_scope()
    tr.block(body, 2)


def _emit_accessor(
    tr: Translator, pou: Pou, pname: str, kind: str, decl: Node, body: Node | None
) -> CType:
    """A property's Get (``P__get()``, returns the property's variable) or Set
    (``P__set(value)``, the property's variable is the value): its variables' ctypes type."""
    blocks = var_blocks(tr.src, decl.declarations, pou.path)
    if any(k != "var" for k, _, _, _ in blocks):
        raise unsupported(decl, pou.path, f"inputs or outputs in {pname}.{kind}")
    t = spec_type(tr.src, decl.return_type, pou.path)
    types = {n: vt for _, n, vt, _ in blocks}
    fields = [(n, ctype_of(vt)) for n, vt in types.items()] + [(pname, ctype_of(t))]
    mtype = type(f"{pou.name}_{pname}_{kind}", (ctypes.Structure,), {"_fields_": fields})
    arg = ", value" if kind == "set" else ""
    tr.emit(1, f"def {pname}__{kind}(self{arg}):", decl)
    tr.emit(2, "v = self.v")
    tr.emit(2, f"m = _M_{pname}__{kind}()")
    if kind == "set":
        tr.emit(2, f"_acopy(m.{pname}, value)" if isinstance(t, ArrayT) else f"m.{pname} = value")
    tr.reset_scope(Scope({**types, pname: t}, tr.fb_vars, pname if kind == "get" else None))
    for _, n, vt, init in blocks:
        if init is not None:
            tr.init_statement(f"m.{n}", vt, init, 2)
    tr.block(body, 2)
    tr.emit(2, f"return m.{pname}" if kind == "get" else "return None")
    tr.reset_scope()
    return mtype


def _properties(tr: Translator, pou: Pou) -> dict[str, tuple[StType, bool, bool]]:
    out: dict[str, tuple[StType, bool, bool]] = {}
    for pname, acc in pou.properties.items():
        decl = next(d for d, _ in acc.values())
        if decl.return_type is None:
            raise unsupported(decl, pou.path, f"property {pname} without a type")
        t = spec_type(tr.src, decl.return_type, pou.path)
        if isinstance(t, ItfT):
            raise unsupported(decl, pou.path, f"property {pname} of an interface type")
        out[pname] = (t, "get" in acc, "set" in acc)
    return out


def _make_gvls(src: Sources, ns: dict[str, Any]) -> dict[str, ctypes.Structure]:
    gvl: dict[str, ctypes.Structure] = {}
    for gname, gvars in src.gvl_vars.items():
        fields = [(n, ctype_of(t)) for n, t, _ in gvars]
        g = type(gname, (ctypes.Structure,), {"_fields_": fields})()
        gvl[gname] = g
        ns[f"G_{gname}"] = g
    return gvl


def _init_gvls(
    src: Sources, path: Path, constants: ConstantOverrides | None, ns: dict[str, Any]
) -> None:
    """GVL initial values (e.g. ``nInterfaceVersion := GVL_CableRefParams.INTERFACE_VERSION``)."""
    for gname, gvars in src.gvl_vars.items():
        for n, t, init in gvars:
            if init is not None:
                gtr = Translator(src, path, {}, {}, constants)
                gtr.init_statement(f"G_{gname}.{n}", t, init, 0)
                exec(compile("\n".join(gtr.lines), f"<st:{gname}>", "exec"), ns)  # noqa: S102


def build(
    src: Sources,
    fb: str,
    bindings: Mapping[str, object],
    constants: ConstantOverrides | None = None,
    cycle_ms: int = 1,
) -> StInstance:
    """Translate ``fb`` (and its methods) into Python once, bind its interface variables to the
    Python objects of ``bindings``; ``constants``: ``{"GVL.NAME": value}`` overrides of GVL
    constants (as if the PLC were compiled with them); ``cycle_ms``: the task's cycle time, by
    which the timers' clock advances at every :meth:`StInstance.cycle`."""
    pou = _checked_fb(src, fb, constants)
    blocks = var_blocks(src, pou.decl.declarations, pou.path)
    fb_vars = {n: t for _, n, t, _ in blocks}
    tr = Translator(src, pou.path, fb_vars, pou.methods, constants)
    tr.fb_actions = set(pou.actions)
    tr.fb_props = _properties(tr, pou)
    clash = (set(tr.fb_props) | tr.fb_actions) & (set(fb_vars) | set(pou.methods))
    if clash:
        raise unsupported(pou.decl, pou.path, f"names used twice: {sorted(clash)}")
    fields = [(n, ctype_of(t)) for _, n, t, _ in blocks if not isinstance(t, ItfT)]
    vars_ctype = type(f"{fb}_vars", (ctypes.Structure,), {"_fields_": fields})
    itf_vars = _interface_vars(src, fb, blocks, bindings)
    _emit_class(tr, pou, blocks, itf_vars)
    method_types = {
        mname: _emit_method(tr, pou, mname, m, body) for mname, (m, body) in pou.methods.items()
    }
    for aname, abody in pou.actions.items():
        _emit_action(tr, aname, abody)
    for pname, acc in pou.properties.items():
        for kind, (decl, body) in acc.items():
            method_types[f"{pname}__{kind}"] = _emit_accessor(tr, pou, pname, kind, decl, body)
    source = "\n".join(tr.lines) + "\n"
    filename = f"<st:{pou.path.name}>"
    ns = tr.namespace()
    clock = [0]
    ns["_clock"] = clock
    gvl = _make_gvls(src, ns)
    for mname, mt in method_types.items():
        ns[f"_M_{mname}"] = mt
    exec(compile(source, filename, "exec"), ns)  # noqa: S102 - code generated from the parsed ST
    _init_gvls(src, pou.path, constants, ns)
    v = vars_ctype()
    for name, expr in tr.prebound.items():  # inner views first: insertion order
        ns[name] = eval(expr, ns, {"v": v})  # noqa: S307 - generated from the parsed ST
    impl = ns["Impl"](v, dict(bindings))
    return StInstance(
        impl, v, gvl, source, filename, tr.line_map, pou.path, clock, tr.line_text, cycle_ms
    )
