"""The check, at start-up, that a Python object bound to an interface variable implements the
interface: every method, its inputs as keywords, and its result, read from the method's return
annotation: ``-> tuple[result, output1, output2, ...]`` (declaration order) for a method with
``VAR_OUTPUT``, else ``-> result`` (``None`` for a method without a result). A method whose
annotation does not give every output (a stub that ignores them) is refused here, not in a
cycle."""

from __future__ import annotations

import collections.abc
import inspect
import typing
from typing import Any

from cableref.plc.st.types import (
    ArrayT,
    ItfMethod,
    ItfT,
    StTranslationError,
    StType,
    is_int,
    is_real,
    type_name,
)

_SEQUENCES = (list, tuple, collections.abc.Sequence, collections.abc.MutableSequence)


def py_name(t: StType | None) -> str:
    """The Python annotation a value of ST type ``t`` has (``bool``, ``int``, ``list[float]``)."""
    if t is None:
        return "None"
    if isinstance(t, ArrayT):
        return f"list[{py_name(t.elem)}]"
    if t == "BOOL":
        return "bool"
    if is_int(t):
        return "int"
    if is_real(t):
        return "float"
    return type_name(t)


def expected(meth: ItfMethod) -> str:
    """The return annotation ``meth`` needs."""
    if meth.outputs:
        parts = [py_name(meth.returns)] + [py_name(t) for _, t in meth.outputs]
        return f"tuple[{', '.join(parts)}]"
    return py_name(meth.returns)


def _fits(t: StType | None, ann: Any) -> bool:
    if ann is Any:
        return True
    if t is None:
        return ann is None or ann is type(None)
    if isinstance(t, ArrayT):
        origin = typing.get_origin(ann) or ann
        return origin in _SEQUENCES or getattr(origin, "__name__", "") == "ndarray"
    if not isinstance(ann, type):
        return False
    if t == "BOOL":
        return issubclass(ann, bool)
    if is_int(t):
        return issubclass(ann, int) and not issubclass(ann, bool)
    if is_real(t):
        return issubclass(ann, float | int) and not issubclass(ann, bool)
    return False


def _result_fits(meth: ItfMethod, ann: Any) -> bool:
    if not meth.outputs:
        return _fits(meth.returns, ann)
    if typing.get_origin(ann) is not tuple:
        return False
    args = typing.get_args(ann)
    want = [meth.returns] + [t for _, t in meth.outputs]
    if len(args) != len(want) or Ellipsis in args:
        return False
    return all(_fits(t, a) for t, a in zip(want, args, strict=True))


def check_binding(itf: ItfT, obj: object, var: str) -> None:
    """StTranslationError unless ``obj`` implements every method of ``itf`` (bound to ``var``)."""
    cls = type(obj).__name__
    for mname, meth in itf.methods.items():
        fn = getattr(obj, mname, None)
        where = f"{var}: {cls}.{mname} ({itf.name}.{mname})"
        if not callable(fn):
            raise StTranslationError(f"{var}: {cls} does not implement {itf.name}.{mname}")
        params = inspect.signature(fn).parameters
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            missing = [n for n, _ in meth.inputs if n not in params]
            if missing:
                raise StTranslationError(f"{where} lacks the inputs {missing}")
        try:
            hints = typing.get_type_hints(fn)
        except Exception as exc:  # noqa: BLE001 - any unresolvable annotation is refused
            raise StTranslationError(f"{where}: its annotations do not resolve ({exc})") from exc
        outs = ", ".join(n for n, _ in meth.outputs)
        gives = f"its result and the outputs {outs}" if outs else "its result"
        if "return" not in hints:
            raise StTranslationError(
                f"{where} has no return annotation: it returns {gives}; annotate it "
                f"-> {expected(meth)}"
            )
        if not _result_fits(meth, hints["return"]):
            raise StTranslationError(
                f"{where} returns {hints['return']!r}: it must return {gives}, -> {expected(meth)}"
            )
