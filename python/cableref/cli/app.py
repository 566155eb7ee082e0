"""The ``cableref`` command line (typer + rich): one app, each command group in its own module.

Every command has ``--help``; ``--json`` prints exactly one JSON object on stdout. Errors that a
user can cause (a ``CablerefError``) are printed as one clear line on stderr with exit code 2, never
as a traceback.
"""

from __future__ import annotations

import sys

import typer
from rich.markup import escape

from cableref.base.errors import CablerefError
from cableref.cli import camera, procedure, report, robot, sim, vision
from cableref.cli._common import console
from cableref.cli.ui import view_cmd

app = typer.Typer(
    name="cableref",
    help="Vision-based look-and-move referencing for cable-driven parallel robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Vision-based look-and-move referencing for cable-driven parallel robots."""


app.command("ik")(robot.ik_cmd)
app.command("calibrate")(vision.calibrate)
app.command("pose")(vision.pose)
app.add_typer(camera.camera_app, name="camera")
app.add_typer(sim.sim_app, name="sim")
app.add_typer(procedure.target_app, name="target")
app.add_typer(procedure.demo_app, name="demo")
app.command("reference")(procedure.reference_cmd)
app.command("home")(procedure.home_cmd)
app.command("report")(report.report)
app.command("view")(view_cmd)


def main() -> None:
    """Entry point: run the app, turning a CablerefError into one clear line and exit code 2."""
    try:
        app()  # standalone: usage errors, --help and Ctrl-C are handled by typer
    except CablerefError as exc:
        # escape: a message quotes user text ("expected [[fx, 0, cx], ...]", a target name),
        # which rich would otherwise read as markup and eat.
        # soft_wrap: one line however long the message and narrow the terminal.
        console.print(
            f"[red]error:[/red] {escape(str(exc))}", markup=True, highlight=False, soft_wrap=True
        )
        sys.exit(2)
