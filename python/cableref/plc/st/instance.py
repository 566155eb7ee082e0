"""One function block of the project, translated into Python **once** and compiled:
:func:`build` returns an :class:`StInstance` whose :meth:`~StInstance.cycle` runs one call of
the FB. The GVLs are ``ctypes`` memory: the simulated PLC serves exactly those bytes over ADS."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from blark import transform as tf

from cableref.base.errors import ConfigError
from cableref.plc.st.cached import Fields, StInstance, Translation, instantiate
from cableref.plc.st.expressions import ConstantOverrides, Scope, VarDecl, spec_type, var_blocks
from cableref.plc.st.sources import guarded
from cableref.plc.st.translator import Translator
from cableref.plc.st.types import (
    ArrayT,
    ItfT,
    Node,
    Pou,
    Sources,
    StType,
    unsupported,
)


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


def _interfaces(src: Sources, blocks: list[VarDecl]) -> dict[str, ItfT]:
    """The FB's interface variables and their (complete) interfaces."""
    out = {}
    for _, n, t, _ in blocks:
        if isinstance(t, ItfT):
            full = src.types[t.name]
            assert isinstance(full, ItfT)
            out[n] = full
    return out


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


def _emit_method(tr: Translator, pou: Pou, mname: str, m: Node, body: Node | None) -> Fields:
    """One method of the FB (its variables in a structure ``m`` of its own): its fields."""
    mblocks = var_blocks(tr.src, m.declarations, pou.path)
    ret = spec_type(tr.src, m.return_type, pou.path) if m.return_type else None
    mfields: Fields = [(n, t) for _, n, t, _ in mblocks]
    if ret is not None:
        mfields.append((mname, ret))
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
    return mfields


def _emit_action(tr: Translator, aname: str, body: Node) -> None:
    """An action: a method without variables of its own, in the FB's scope."""
    tr.emit(1, f"def {aname}(self):", body)
    tr.emit(2, "v = self.v")
    tr.reset_scope()
    tr.block(body, 2)


def _emit_accessor(
    tr: Translator, pou: Pou, pname: str, kind: str, decl: Node, body: Node | None
) -> Fields:
    """A property's Get (``P__get()``, returns the property's variable) or Set
    (``P__set(value)``, the property's variable is the value): its variables' ctypes type."""
    blocks = var_blocks(tr.src, decl.declarations, pou.path)
    if any(k != "var" for k, _, _, _ in blocks):
        raise unsupported(decl, pou.path, f"inputs or outputs in {pname}.{kind}")
    t = spec_type(tr.src, decl.return_type, pou.path)
    types = {n: vt for _, n, vt, _ in blocks}
    fields: Fields = [*types.items(), (pname, t)]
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
    return fields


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


def _gvl_init(
    src: Sources, path: Path, constants: ConstantOverrides | None
) -> list[tuple[str, str]]:
    """The Python of the GVLs' initial values (``nInterfaceVersion := GVL_CableRefParams.
    INTERFACE_VERSION``), one entry per variable with one."""
    out = []
    for gname, gvars in src.gvl_vars.items():
        for n, t, init in gvars:
            if init is not None:
                gtr = Translator(src, path, {}, {}, constants)
                gtr.init_statement(f"G_{gname}.{n}", t, init, 0)
                out.append((gname, "\n".join(gtr.lines)))
    return out


def translate(src: Sources, fb: str, constants: ConstantOverrides | None = None) -> Translation:
    """Translate ``fb`` (and its methods, properties, actions) into Python: what an instance is
    made from (:func:`~cableref.plc.st.cached.instantiate`); StTranslationError for what the
    executor cannot run, named with its file and line."""
    pou = _checked_fb(src, fb, constants)
    with guarded(pou.path):
        return _translate(src, pou, fb, constants)


def _translate(src: Sources, pou: Pou, fb: str, constants: ConstantOverrides | None) -> Translation:
    blocks = var_blocks(src, pou.decl.declarations, pou.path)
    fb_vars = {n: t for _, n, t, _ in blocks}
    tr = Translator(src, pou.path, fb_vars, pou.methods, constants)
    tr.fb_actions = set(pou.actions)
    tr.fb_props = _properties(tr, pou)
    clash = (set(tr.fb_props) | tr.fb_actions) & (set(fb_vars) | set(pou.methods))
    if clash:
        raise unsupported(pou.decl, pou.path, f"names used twice: {sorted(clash)}")
    interfaces = _interfaces(src, blocks)
    _emit_class(tr, pou, blocks, list(interfaces))
    method_fields = {
        mname: _emit_method(tr, pou, mname, m, body) for mname, (m, body) in pou.methods.items()
    }
    for aname, abody in pou.actions.items():
        _emit_action(tr, aname, abody)
    for pname, acc in pou.properties.items():
        for kind, (decl, body) in acc.items():
            method_fields[f"{pname}__{kind}"] = _emit_accessor(tr, pou, pname, kind, decl, body)
    return Translation(
        fb=fb,
        source="\n".join(tr.lines) + "\n",
        filename=f"<st:{pou.path.name}>",
        st_path=pou.path,
        line_map=tr.line_map,
        line_text=tr.line_text,
        vars_fields=[(n, t) for _, n, t, _ in blocks if not isinstance(t, ItfT)],
        method_fields=method_fields,
        gvl_fields={g: [(n, t) for n, t, _ in gv] for g, gv in src.gvl_vars.items()},
        gvl_init=_gvl_init(src, pou.path, constants),
        prebound=dict(tr.prebound),
        interfaces=interfaces,
    )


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
    which the timers' clock advances at every :meth:`StInstance.cycle`. Without a cache:
    :func:`~cableref.plc.st.cached.build_project` is the cached start."""
    return instantiate(translate(src, fb, constants), bindings, cycle_ms)
