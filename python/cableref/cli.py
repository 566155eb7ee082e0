"""The ``cableref`` command line (typer + rich).

Every command has ``--help``; ``--json`` prints exactly one JSON object on stdout. Errors that a
user can cause (a ``CablerefError``) are printed as one clear line on stderr with exit code 2, never
as a traceback.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from cableref.errors import CablerefError

app = typer.Typer(
    name="cableref",
    help="Vision-based look-and-move referencing for cable-driven parallel robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)


@app.callback()
def _root() -> None:
    """Vision-based look-and-move referencing for cable-driven parallel robots."""


out = Console()


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (the contract of every ``--json`` option)."""
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    sys.stdout.flush()


def parse_floats(text: str, n: int, what: str) -> list[float]:
    """Parse ``"1,2,3"`` into exactly ``n`` finite floats, naming ``what`` on error."""
    parts = [p.strip() for p in text.split(",") if p.strip() != ""]
    if len(parts) != n:
        raise CablerefError(f"{what}: expected {n} comma-separated numbers, got {len(parts)}")
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise CablerefError(f"{what}: not a number in {text!r}") from exc
    if not all(math.isfinite(v) for v in values):
        raise CablerefError(f"{what}: values must be finite, got {text!r}")
    return values


@app.command("ik")
def ik_cmd(
    robot_file: Annotated[Path, typer.Argument(help="Robot file (TOML).")],
    pose: Annotated[
        str,
        typer.Option(help="Platform pose x,y,z,a,b,c (m and rad unless --mm / --deg)."),
    ] = "0,0,0,0,0,0",
    deg: Annotated[bool, typer.Option("--deg", help="Angles a,b,c are in degrees.")] = False,
    mm: Annotated[bool, typer.Option("--mm", help="Position x,y,z is in millimetres.")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Inverse kinematics: cable lengths, swivel and wrap angles of one pose."""
    from cableref.robot import Robot

    robot = Robot.from_toml(robot_file)
    x = parse_floats(pose, 6, "--pose")
    if mm:
        x[:3] = [v / 1000.0 for v in x[:3]]
    if deg:
        x[3:] = [math.radians(v) for v in x[3:]]
    d = robot.ik_details(x)
    if json_out:
        print_json(
            {
                "robot": robot.name,
                "pose": x,
                "lengths_m": d.lengths.tolist(),
                "swivel_deg": [math.degrees(v) for v in d.swivel_angles],
                "wrap_deg": [math.degrees(v) for v in d.wrap_angles],
                "within_limits": bool(d.within_limits),
            }
        )
        return
    table = Table(title=f"{robot.name}: IK at pose {', '.join(f'{v:g}' for v in x)}")
    for col in ("cable", "length [m]", "swivel [deg]", "wrap [deg]", "limits [m]"):
        table.add_column(col, justify="right")
    for i in range(robot.n_cables):
        lo, hi = robot.length_limits[i]
        table.add_row(
            str(i),
            f"{d.lengths[i]:.6f}",
            f"{math.degrees(d.swivel_angles[i]):.3f}",
            f"{math.degrees(d.wrap_angles[i]):.3f}",
            f"[{lo:g}, {hi:g}]",
        )
    out.print(table)
    if not d.within_limits:
        console.print("[yellow]warning: some cable lengths are outside their limits[/yellow]")


# --- command registrations from the sub-packages (each adds its own lines here) ---
from cableref.vision import cli as _vision_cli  # noqa: E402

app.command("calibrate")(_vision_cli.calibrate)
app.command("pose")(_vision_cli.pose)

from cableref.camera import cli as _camera_cli  # noqa: E402

app.add_typer(_camera_cli.camera_app, name="camera")

from cableref.plc import cli as _plc_cli  # noqa: E402

app.add_typer(_plc_cli.sim_app, name="sim")

from cableref.procedure import cli as _procedure_cli  # noqa: E402

app.add_typer(_procedure_cli.target_app, name="target")
app.add_typer(_procedure_cli.demo_app, name="demo")
app.command("reference")(_procedure_cli.reference_cmd)
app.command("home")(_procedure_cli.home_cmd)

from cableref.procedure import report_cli as _report_cli  # noqa: E402

app.command("report")(_report_cli.report)


def main() -> None:
    """Entry point: run the app, turning a CablerefError into one clear line and exit code 2."""
    try:
        app()  # standalone: usage errors, --help and Ctrl-C are handled by typer
    except CablerefError as exc:
        console.print(f"[red]error:[/red] {exc}", markup=True, highlight=False)
        sys.exit(2)


if __name__ == "__main__":
    main()
