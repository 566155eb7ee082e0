"""The standard function blocks of TwinCAT's Tc2_Standard that the executor runs: the timers
TON and TOF, the edge detectors R_TRIG and F_TRIG.

An instance is a structure of the FB's memory (its fields as Beckhoff names them: ``IN``, ``PT``,
``Q``, ``ET`` and the internal ``M``, ``StartTime``; ``CLK``, ``Q``, ``M``), so ``tonA.Q`` reads
as any structure field. A call ``tonA(IN := x, PT := T#5MS, Q => b)`` stores the inputs given
(the others keep their values, as on the PLC), runs the FB at the task's time (``TIME()``: the
start of the cycle, in ms, counted by the simulated PLC's cycles) and copies the outputs asked
for. TIME is an unsigned 32-bit count of ms (it wraps after 49.7 days, as on the PLC).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cableref.plc.st.types import StructT, StType, struct_ctype

_TIMER: list[tuple[str, StType]] = [
    ("IN", "BOOL"),
    ("PT", "TIME"),
    ("Q", "BOOL"),
    ("ET", "TIME"),
    ("M", "BOOL"),
    ("StartTime", "TIME"),
]
_TRIG: list[tuple[str, StType]] = [("CLK", "BOOL"), ("Q", "BOOL"), ("M", "BOOL")]

#: name -> (fields, inputs, outputs)
_SPECS: dict[str, tuple[list[tuple[str, StType]], tuple[str, ...], tuple[str, ...]]] = {
    "TON": (_TIMER, ("IN", "PT"), ("Q", "ET")),
    "TOF": (_TIMER, ("IN", "PT"), ("Q", "ET")),
    "R_TRIG": (_TRIG, ("CLK",), ("Q",)),
    "F_TRIG": (_TRIG, ("CLK",), ("Q",)),
}


def _make(name: str) -> StructT:
    st = StructT(name, list(_SPECS[name][0]), packed=False, std_fb=name)
    st.ctype = struct_ctype(st)
    return st


STD_FBS: dict[str, StructT] = {name: _make(name) for name in _SPECS}


def std_fb_inputs(name: str) -> tuple[str, ...]:
    return _SPECS[name][1]


def std_fb_outputs(name: str) -> tuple[str, ...]:
    return _SPECS[name][2]


_MASK = 0xFFFFFFFF


def _elapsed(fb: Any, now: int) -> int:
    return int(now - fb.StartTime) & _MASK


def ton(fb: Any, now: int) -> None:
    """On-delay: Q rises PT after IN rose, falls with IN; ET counts up to PT."""
    if not fb.IN:
        fb.Q, fb.ET, fb.M = False, 0, False
        return
    if not fb.M:
        fb.M, fb.StartTime = True, now
    et = _elapsed(fb, now)
    if et >= fb.PT:
        fb.Q, fb.ET = True, fb.PT
    else:
        fb.Q, fb.ET = False, et


def tof(fb: Any, now: int) -> None:
    """Off-delay: Q rises with IN, falls PT after IN fell; ET counts up to PT."""
    if fb.IN:
        fb.Q, fb.ET, fb.M = True, 0, False
        return
    if not fb.Q:
        return
    if not fb.M:
        fb.M, fb.StartTime = True, now
    et = _elapsed(fb, now)
    if et >= fb.PT:
        fb.Q, fb.ET = False, fb.PT
    else:
        fb.ET = et


def r_trig(fb: Any, now: int) -> None:
    """Rising edge: Q for one call when CLK went FALSE -> TRUE (M: CLK of the last call)."""
    clk = bool(fb.CLK)
    fb.Q = clk and not fb.M
    fb.M = clk


def f_trig(fb: Any, now: int) -> None:
    """Falling edge: Q for one call when CLK went TRUE -> FALSE (M: CLK of the last call; the
    IEC's M is its negation, initially TRUE: no edge at the first call)."""
    clk = bool(fb.CLK)
    fb.Q = fb.M and not clk
    fb.M = clk


_RUN: dict[str, Callable[[Any, int], None]] = {
    "TON": ton,
    "TOF": tof,
    "R_TRIG": r_trig,
    "F_TRIG": f_trig,
}


def call_std_fb(name: str) -> Callable[..., tuple[Any, ...]]:
    """``(instance, now, **inputs) -> (None, *outputs)``: one call of the FB ``name``."""
    run = _RUN[name]
    outputs = _SPECS[name][2]

    def call(fb: Any, now: int, **inputs: Any) -> tuple[Any, ...]:
        for k, v in inputs.items():
            setattr(fb, k, v)
        run(fb, now)
        return (None, *(getattr(fb, o) for o in outputs))

    return call


#: The names the generated code calls (``_fb_TON(instance, _clock[0], IN=...)``).
STD_FB_HELPERS: dict[str, Callable[..., Any]] = {
    f"_fb_{name}": call_std_fb(name) for name in _SPECS
}
