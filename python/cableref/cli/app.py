"""The ``cableref`` command line (typer + rich): one app, each command group in its own module.

Every command has ``--help``; ``--json`` prints exactly one JSON object on stdout. Errors that a
user can cause (a ``CablerefError``) are printed as one clear line on stderr with exit code 2, never
as a traceback.

Exit codes: 0 done, 2 an input error or a link / device failure, 3 a run that did not converge,
130 Ctrl-C (SIGINT) and 143 SIGTERM, both after the run's stop path (halt, end record, report).
"""

from __future__ import annotations

import sys
from typing import Any

import typer
from rich.console import Console
from typer.exceptions import TyperException

from cableref.base.errors import CablerefError
from cableref.base.signals import Interrupted, stop_signals
from cableref.cli import camera, pattern, plc, procedure, report, robot, sim, study, vision
from cableref.cli._common import console, literal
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
app.add_typer(vision.vision_app, name="vision")
app.add_typer(pattern.pattern_app, name="pattern")
app.add_typer(camera.camera_app, name="camera")
app.add_typer(sim.sim_app, name="sim")
app.add_typer(plc.plc_app, name="plc")
app.add_typer(study.study_app, name="study")
app.add_typer(procedure.target_app, name="target")
app.add_typer(procedure.demo_app, name="demo")
app.command("reference")(procedure.reference_cmd)
app.command("home")(procedure.home_cmd)
app.command("report")(report.report)
app.command("view")(view_cmd)


def _usage_line(exc: TyperException) -> str:
    """A click usage error (an unknown option, a missing ``--cell``, ``--seed abc``) as one line:
    the command, click's message, and where the help is."""
    ctx: Any = getattr(exc, "ctx", None)
    where = f"{ctx.command_path}: " if ctx is not None else ""
    fmt = getattr(exc, "format_message", None)
    text = " ".join((fmt() if callable(fmt) else str(exc)).split())
    hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
    return f"{where}{text}{hint}"


def main() -> None:
    """Entry point: run the app, turning a CablerefError into one clear line and exit code 2,
    a usage error (click's) into one line and exit code 2 too, and a stop signal into exit code
    128 + its number once the stop path has run. ``--help`` prints as typer prints it."""
    # SIGINT and SIGTERM raise Interrupted wherever the main thread is, so that a run's stop
    # path (halt, end record, report) runs for both; click would turn a KeyboardInterrupt into
    # "Aborted!" and exit code 1 instead.
    stop_signals()
    try:
        # Not standalone: click's errors come here instead of its five-line box. --help and
        # typer.Exit end as an exit code returned.
        code = app(standalone_mode=False)
    except typer.Abort:
        # A prompt's end of input that no command turned into its own answer.
        console.print("[red]error:[/red] no answer (end of input)", markup=True, highlight=False)
        sys.exit(2)
    except TyperException as exc:  # click's errors, as typer vendors click
        ctx: Any = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            # ``cableref`` or ``cableref demo`` alone: the help, as without a command.
            Console().print(ctx.get_help(), markup=False, highlight=False)
            sys.exit(2)
        console.print(
            f"[red]error:[/red] {literal(_usage_line(exc))}",
            markup=True,
            highlight=False,
            soft_wrap=True,
        )
        sys.exit(2)
    except CablerefError as exc:
        # escape: a message quotes user text ("expected [[fx, 0, cx], ...]", a target name),
        # which rich would otherwise read as markup and eat.
        # soft_wrap: one line however long the message and narrow the terminal.
        console.print(
            f"[red]error:[/red] {literal(exc)}", markup=True, highlight=False, soft_wrap=True
        )
        sys.exit(2)
    except Interrupted as exc:
        console.print(f"[yellow]{literal(exc)}[/yellow]", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    if isinstance(code, int) and code:
        sys.exit(code)
