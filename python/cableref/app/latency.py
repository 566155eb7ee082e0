"""``cableref camera latency``: measure a cell's camera latency with probe moves of its own
controller, and store it in the cell file (``[camera] latency_ms``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from cableref.app.cell import CellConfig, write_camera_latency
from cableref.app.runtime import open_cell
from cableref.base.errors import StorageError
from cableref.base.files import atomic_write_text, check_writable, keep_elsewhere
from cableref.procedure.latency import measure_latency
from cableref.procedure.run import halting_on_error


def cell_latency(
    cfg: CellConfig,
    *,
    fast: bool = True,
    probe_mm: float = 2.0,
    axis: str = "x",
    repeats: int = 3,
    probe_s: float = 1.0,
    write: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Measure the camera latency of the cell ``cfg`` (:func:`measure_latency` on its controller,
    camera and clock; the controller halted on every exception) and, with ``write``, store the
    median in its cell file. Returns the figures and ``written``: the file, the key and the line
    written (None without ``write``)."""
    cell_file = Path(cfg.path).resolve()
    if write:  # before any probe move: a measurement is never taken only to be lost
        check_writable(cell_file, "cell file (camera latency --write)")
    with open_cell(cfg, fast=fast) as rt, halting_on_error(rt.controller):
        res = measure_latency(
            rt.rig,
            probe_mm=probe_mm,
            axis=axis,
            repeats=repeats,
            probe_s=probe_s,
            progress=progress,
        )
    out = {"cell": str(cfg.path), **res.to_dict(), "written": None}
    if write:
        n = len(res.samples_s)
        stamp = datetime.now(UTC).strftime("%Y-%m-%dT%H:%MZ")
        latency_ms = round(res.latency_s * 1000.0, 1)
        try:
            line = write_camera_latency(
                cfg.path,
                latency_ms,
                f"cableref camera latency, {stamp}: spread {res.spread_s * 1000:.1f} ms over {n}",
            )
        except OSError as exc:  # a full disk after the probe moves: keep what was measured
            text = json.dumps(out, indent=2, allow_nan=False) + "\n"
            said = keep_elsewhere(
                lambda q: atomic_write_text(q, text),
                cell_file,
                f"camera latency {latency_ms:.1f} ms",
                exc,
                name="cableref-latency-{stamp}.json",
            )
            raise StorageError(said) from None
        out["written"] = {
            "file": str(cell_file),
            "key": "camera.latency_ms",
            "line": line,
        }
    return out


__all__ = ["cell_latency"]
