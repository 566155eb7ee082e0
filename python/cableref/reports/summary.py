"""``summary.json``: a run's outcome and per-iteration table as JSON, and :func:`write_report`,
which renders the three files of a run's report into its directory."""

from __future__ import annotations

import json
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from cableref.base.files import atomic_write_bytes
from cableref.base.jsonsafe import plain_json
from cableref.procedure.records import Record
from cableref.reports.html import render_html
from cableref.reports.plot import render_convergence_png
from cableref.reports.run import RunData, iteration_rows, load_run, time_totals

PNG_NAME = "convergence.png"
SUMMARY_NAME = "summary.json"
HTML_NAME = "report.html"


def _json(rec: Record | None) -> dict[str, Any] | None:
    return None if rec is None else rec.to_json()


def build_summary(run: RunData, files: Mapping[str, Path] | None = None) -> dict[str, Any]:
    """The content of ``summary.json``."""
    end, s = run.end, run.summary
    rows = iteration_rows(run)
    # NaN (a vector missing from the log) is null in summary.json: JSON has no NaN
    out: dict[str, Any] = plain_json(
        {
            "run_dir": str(run.run_dir),
            "generated_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "status": end.status.label if end else s.status if s else "incomplete",
            "converged": end.converged if end else s.converged if s else False,
            "iterations": end.iterations if end else s.iterations if s else None,
            "message": end.message if end else s.message if s else "the log has no end event",
            "strategy": run.start.strategy if run.start else s.strategy if s else None,
            "target": run.start.target if run.start else None,
            "params": run.params,
            "demo": _json(run.demo),
            "summary": _json(run.summary),
            "end": _json(run.end),
            "ground_truth": run.ground_truth,
            "incidents": [r.to_json() for r in run.incidents],
            "unreadable_lines": [{"line": u.line, "reason": u.reason} for u in run.unreadable],
            "per_iteration": rows,
            # where the procedure's time went, by phase (the rows' time_s summed)
            "time_s": time_totals(run, rows),
            "files": {k: str(p) for k, p in (files or {}).items()},
        },
        nonfinite_to_none=True,
    )
    return out


def write_report(run_dir: str | Path) -> dict[str, Path]:
    """Render the report of one run into its directory.

    Writes ``convergence.png``, ``summary.json`` and ``report.html`` (each atomically) and returns
    their paths under the keys ``convergence_png``, ``summary_json`` and ``report_html``. Raises a
    CablerefError when ``run_dir`` is not a run directory or its log is empty.
    """
    run = load_run(run_dir)
    d = run.run_dir
    files = {
        "convergence_png": d / PNG_NAME,
        "summary_json": d / SUMMARY_NAME,
        "report_html": d / HTML_NAME,
    }
    png = render_convergence_png(run)
    atomic_write_bytes(files["convergence_png"], png)
    summary = build_summary(run, files)
    atomic_write_bytes(
        files["summary_json"],
        (json.dumps(summary, indent=2, allow_nan=False) + "\n").encode("utf-8"),
    )
    atomic_write_bytes(files["report_html"], render_html(run, png, summary).encode("utf-8"))
    return files


__all__ = ["HTML_NAME", "PNG_NAME", "SUMMARY_NAME", "build_summary", "write_report"]
