"""One function block of the project, translated into Python **once** and compiled:
:func:`build` returns an :class:`StInstance` whose :meth:`~StInstance.cycle` runs one call of
the FB. The GVLs are ``ctypes`` memory: the simulated PLC serves exactly those bytes over ADS."""

from __future__ import annotations

import ctypes
import inspect
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from blark import transform as tf

from cableref.base.errors import ConfigError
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


def _check_binding(itf: ItfT, obj: object, var: str) -> None:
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
        _check_binding(full, bindings[n], n)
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
    tr.block(body, 2)
    if any(k == "output" for k, _, _, _ in mblocks):
        raise unsupported(m, pou.path, "VAR_OUTPUT of the FB's own methods")
    tr.emit(2, f"return m.{mname}" if ret is not None else "return None")
    tr.reset_scope()
    return mtype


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
) -> StInstance:
    """Translate ``fb`` (and its methods) into Python once, bind its interface variables to the
    Python objects of ``bindings``; ``constants``: ``{"GVL.NAME": value}`` overrides of GVL
    constants (as if the PLC were compiled with them)."""
    pou = _checked_fb(src, fb, constants)
    blocks = var_blocks(src, pou.decl.declarations, pou.path)
    fb_vars = {n: t for _, n, t, _ in blocks}
    tr = Translator(src, pou.path, fb_vars, pou.methods, constants)
    fields = [(n, ctype_of(t)) for _, n, t, _ in blocks if not isinstance(t, ItfT)]
    vars_ctype = type(f"{fb}_vars", (ctypes.Structure,), {"_fields_": fields})
    itf_vars = _interface_vars(src, fb, blocks, bindings)
    _emit_class(tr, pou, blocks, itf_vars)
    method_types = {
        mname: _emit_method(tr, pou, mname, m, body) for mname, (m, body) in pou.methods.items()
    }
    source = "\n".join(tr.lines) + "\n"
    filename = f"<st:{pou.path.name}>"
    ns = tr.namespace()
    gvl = _make_gvls(src, ns)
    for mname, mt in method_types.items():
        ns[f"_M_{mname}"] = mt
    exec(compile(source, filename, "exec"), ns)  # noqa: S102 - code generated from the parsed ST
    _init_gvls(src, pou.path, constants, ns)
    v = vars_ctype()
    for name, expr in tr.prebound.items():  # inner views first: insertion order
        ns[name] = eval(expr, ns, {"v": v})  # noqa: S307 - generated from the parsed ST
    impl = ns["Impl"](v, dict(bindings))
    return StInstance(impl, v, gvl, source, filename, tr.line_map, pou.path)
