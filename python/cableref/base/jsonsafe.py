"""Values made JSON-able: the one place that turns numpy arrays and scalars, paths and tuples into
the types :func:`json.dumps` writes (the run log and the reports share it)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np


def plain_json(v: Any, *, nonfinite_to_none: bool = False) -> Any:
    """``v`` with numpy arrays as lists, numpy scalars as Python numbers, paths as strings,
    tuples as lists and mapping keys as strings, recursively.

    ``nonfinite_to_none``: NaN and infinities become None (JSON has no NaN). Off by default, so
    that a NaN reaching the run log is an error there (``json.dumps(allow_nan=False)``) instead of
    a silent null; the reports turn them on, as a missing value is what a NaN means to them.
    """
    if isinstance(v, np.ndarray):
        return plain_json(v.tolist(), nonfinite_to_none=nonfinite_to_none)
    if isinstance(v, np.generic):  # before float: np.float64 is a float subclass
        return plain_json(v.item(), nonfinite_to_none=nonfinite_to_none)
    if isinstance(v, float):
        return v if not nonfinite_to_none or math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): plain_json(x, nonfinite_to_none=nonfinite_to_none) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [plain_json(x, nonfinite_to_none=nonfinite_to_none) for x in v]
    if isinstance(v, Path):
        return str(v)
    return v


__all__ = ["plain_json"]
