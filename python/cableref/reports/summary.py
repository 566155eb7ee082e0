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
from cableref.reports.html import render_html
from cableref.reports.plot import render_convergence_png
from cableref.reports.run import RunData, iteration_rows, load_run, time_totals

PNG_NAME = "convergence.png"
SUMMARY_NAME = "summary.json"
HTML_NAME = "report.html"


def build_summary(run: RunData, files: Mapping[str, Path] | None = None) -> dict[str, Any]:
    """The content of ``summary.json``."""
    end = run.end or {}
    s = run.summary or {}
    rows = iteration_rows(run)
    # NaN (a vector missing from the log) is null in summary.json: JSON has no NaN
    out: dict[str, Any] = plain_json(
        {
            "run_dir": str(run.run_dir),
            "generated_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "status": end.get("status", s.get("status", "incomplete")),
            "converged": bool(end.get("converged", s.get("converged", False))),
            "iterations": end.get("iterations", s.get("iterations")),
            "message": end.get("message", s.get("message", "the log has no end event")),
            "strategy": (run.start or {}).get("strategy", s.get("strategy")),
            "target": (run.start or {}).get("target"),
            "params": run.params,
            "demo": run.demo,
            "summary": run.summary,
            "end": run.end,
            "ground_truth": run.ground_truth,
            "incidents": run.incidents,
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
