"""What every command shares: the consoles, the JSON contract, number parsing."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

from rich.console import Console

from cableref.base.errors import InputError

console = Console(stderr=True)


out = Console()


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (the contract of every ``--json`` option)."""
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    sys.stdout.flush()


def parse_floats(text: str, n: int, what: str) -> list[float]:
    """Parse ``"1,2,3"`` into exactly ``n`` finite floats, naming ``what`` on error."""
    parts = [p.strip() for p in text.split(",") if p.strip() != ""]
    if len(parts) != n:
        raise InputError(f"{what}: expected {n} comma-separated numbers, got {len(parts)}")
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise InputError(f"{what}: not a number in {text!r}") from exc
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{what}: values must be finite, got {text!r}")
    return values
