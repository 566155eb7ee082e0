"""Structured Text of the TwinCAT project, parsed by blark and run in Python.

:func:`load_sources` parses every object of the ``.plcproj`` with blark (the TwinCAT 3 parser;
each file once, cached in the process and on disk: :mod:`~cableref.plc.st.parse_cache`) and
builds the type model of its DUTs and GVLs (:mod:`~cableref.plc.st.types`): enums, packed
structures as ``ctypes`` structures (their layout *is* the PLC's), global variables and
constants. :func:`build` translates one function block (its body and methods) into Python source
**once** (:mod:`~cableref.plc.st.expressions`, :mod:`~cableref.plc.st.translator`), compiles it,
and returns an :class:`StInstance` whose :meth:`~StInstance.cycle` runs one call of the FB
(:mod:`~cableref.plc.st.instance`); its ``python_source`` is the generated code.

The translated subset is what ``FB_CableRefBridge`` uses: declarations with initial values,
assignments, IF / CASE / FOR / WHILE / REPEAT / EXIT / CONTINUE / RETURN, arithmetic, comparisons,
MOD, AND / OR / XOR / NOT, arrays (bounds checked, as TwinCAT's CheckBounds), structures, enums,
method calls with ``:=`` inputs and ``=>`` outputs, properties (Get and Set), actions, ``THIS^``,
TIME literals, the standard function blocks TON, TOF, R_TRIG and F_TRIG
(:mod:`~cableref.plc.st.stdfbs`), and the standard functions MIN, MAX, ABS, SQRT, LIMIT, SEL,
TRUNC and the ``<type>_TO_<type>`` conversions. Anything else is a
:class:`StTranslationError` naming the construct, the file and the line, at start-up.

:func:`build_project` is the cached start (:mod:`~cableref.plc.st.cached`): the translated
project is kept on disk, keyed by the hash of its files, and a warm start imports no blark.

Semantics kept from TwinCAT: every store is to typed memory (ctypes wraps integers to their width),
operands of AND / OR are both evaluated (no short circuit), REAL to integer conversions round half
away from zero, integer ``/`` truncates towards zero. Not kept: intermediate integer results are not
wrapped to 32 bits (the FB stays far from 2**32).
"""

from typing import TYPE_CHECKING, Any

from cableref.plc.st.cached import StartupCost, StInstance, build_project
from cableref.plc.st.types import (
    ArrayT,
    EnumT,
    ItfT,
    Sources,
    StructT,
    StRuntimeError,
    StTranslationError,
    ctype_of,
    type_name,
)

if TYPE_CHECKING:
    from cableref.plc.st.instance import build
    from cableref.plc.st.sources import load_sources

#: What needs blark (the parser and translator): imported on first use, so that a warm start
#: (build_project from the cache) never imports it.
_LAZY = {"build": "cableref.plc.st.instance", "load_sources": "cableref.plc.st.sources"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ArrayT",
    "EnumT",
    "ItfT",
    "StInstance",
    "StRuntimeError",
    "StTranslationError",
    "StartupCost",
    "StructT",
    "Sources",
    "build",
    "build_project",
    "ctype_of",
    "load_sources",
    "type_name",
]
