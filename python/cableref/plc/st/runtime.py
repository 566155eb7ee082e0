"""What the generated Python calls at run time: bounds-checked indexing, TwinCAT's integer
division and rounding, wrapping to a type's width, array and structure copies."""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable, Sequence
from typing import Any

from cableref.plc.st.stdfbs import STD_FB_HELPERS
from cableref.plc.st.types import StRuntimeError


def round_half_away(x: float) -> int:
    if not math.isfinite(x):
        raise StRuntimeError(f"conversion of {x} to an integer")
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def wrap(x: int, bits: int, signed: bool) -> int:
    x &= (1 << bits) - 1
    if signed and x >= 1 << (bits - 1):
        x -= 1 << bits
    return x


def index(i: int, lo: int, hi: int, where: str) -> int:
    if lo <= i <= hi:
        return i - lo
    raise StRuntimeError(f"{where} index {i} outside [{lo}..{hi}]")


def idiv(a: int, b: int) -> int:
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def imod(a: int, b: int) -> int:
    return a - idiv(a, b) * b


def acopy(dst: Any, src: Sequence[Any]) -> None:
    """``dst := src`` for arrays (a ctypes array, from one of its type or a sequence)."""
    if isinstance(src, ctypes.Array) and type(src) is type(dst):
        ctypes.memmove(ctypes.addressof(dst), ctypes.addressof(src), ctypes.sizeof(dst))
    else:
        dst[:] = list(src)


def acopy_struct(dst: ctypes.Structure, src: ctypes.Structure) -> None:
    ctypes.memmove(ctypes.addressof(dst), ctypes.addressof(src), ctypes.sizeof(dst))


def call_outputs(result: Sequence[Any], *setters: Callable[[Any], None]) -> Any:
    """A call with ``=>`` outputs: a Python method returns ``(ret, out1, out2, ...)``."""
    if not isinstance(result, tuple | list) or len(result) != len(setters) + 1:
        raise StRuntimeError(
            f"the call returned {result!r:.80}, not its result and {len(setters)} outputs"
        )
    for s, v in zip(setters, result[1:], strict=True):
        s(v)
    return result[0]


#: The names the generated code sees.
HELPERS: dict[str, Callable[..., Any]] = {
    "_ix": index,
    "_idiv": idiv,
    "_imod": imod,
    "_acopy": acopy,
    "_acopy_struct": acopy_struct,
    "_co": call_outputs,
    "_round": round_half_away,
    "_wrap": wrap,
    "_sqrt": math.sqrt,
    "_trunc": math.trunc,
    **STD_FB_HELPERS,
}
