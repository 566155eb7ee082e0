"""``cableref report RUN_DIR``: render a run's report again (registered in :mod:`cableref.cli`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cableref.cli._common import JsonOpt, print_json


def report(
    run_dir: Annotated[
        Path, typer.Argument(help="Run directory (the one with log.jsonl).", show_default=False)
    ],
    json_out: JsonOpt = False,
) -> None:
    """Render a run's report again: convergence.png, summary.json and report.html."""
    import json

    from cableref.base.files import read_input_text
    from cableref.reports import write_report

    files = write_report(run_dir)
    summary = json.loads(read_input_text(files["summary_json"], "run summary"))
    if json_out:
        print_json(
            {
                "run_dir": str(run_dir),
                "status": summary.get("status"),
                "converged": summary.get("converged"),
                "iterations": summary.get("iterations"),
                **{k: str(p) for k, p in files.items()},
            }
        )
        return
    typer.echo(f"{run_dir}: {summary.get('status')} ({summary.get('message', '')})", err=True)
    for p in files.values():
        typer.echo(str(p))
