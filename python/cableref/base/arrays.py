"""Input conversion shared by the public wrappers: float64 arrays with checked shapes."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cableref.base.errors import InputError

F64 = NDArray[np.float64]


def as_f64(x: ArrayLike, name: str, *, finite: bool = True) -> F64:
    """``x`` as a C-contiguous float64 array, or a CablerefError naming ``name``."""
    try:
        a = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected numbers, got {type(x).__name__}") from exc
    if finite and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        where = ", ".join(str(int(i)) for i in bad)
        raise InputError(f"{name}[{where}] is not finite ({a[tuple(bad)]})")
    return a


def check_shape(a: F64, name: str, *shapes: tuple[int | None, ...]) -> F64:
    """Refuse ``a`` unless its shape matches one of ``shapes`` (None matches any length)."""
    for s in shapes:
        if len(s) == a.ndim and all(w is None or w == n for w, n in zip(s, a.shape, strict=True)):
            return a
    want = " or ".join(
        str(tuple("N" if w is None else w for w in s)).replace("'", "") for s in shapes
    )
    raise InputError(f"{name}: expected shape {want}, got {a.shape}")


def pose6(x: ArrayLike, name: str = "pose") -> F64:
    """One pose ``[x, y, z, a, b, c]``."""
    return check_shape(as_f64(x, name), name, (6,))
