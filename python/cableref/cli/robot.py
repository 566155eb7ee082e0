"""``cableref ik``: the robot face on the command line."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from cableref.base.errors import InputError
from cableref.cli._common import JsonOpt, console, literal, out, parse_floats, print_json
from cableref.robot import Robot

#: The largest angle of ``--pose`` (rad): one turn.
MAX_ANGLE_RAD = 2 * math.pi


def ik_cmd(
    robot_file: Annotated[Path, typer.Argument(help="Robot file (TOML).")],
    pose: Annotated[
        str,
        typer.Option(help="Platform pose x,y,z,a,b,c (m and rad unless --mm / --deg)."),
    ] = "0,0,0,0,0,0",
    deg: Annotated[bool, typer.Option("--deg", help="Angles a,b,c are in degrees.")] = False,
    mm: Annotated[bool, typer.Option("--mm", help="Position x,y,z is in millimetres.")] = False,
    json_out: JsonOpt = False,
) -> None:
    """Inverse kinematics: cable lengths, swivel and wrap angles of one pose."""
    robot = Robot.from_toml(robot_file)
    x = parse_floats(pose, 6, "--pose")
    # An angle of at most a turn, in the unit given: 1e300 deg is finite, but its sine is noise
    # and the lengths of it no pose's (a position too far is refused by the core, by cable).
    turn, unit = (360.0, "deg") if deg else (MAX_ANGLE_RAD, "rad")
    for k in range(3, 6):
        if abs(x[k]) > turn:
            raise InputError(
                f"--pose: {'xyzabc'[k]} must be within +-{turn:g} {unit}, got {x[k]:g}"
            )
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
    pose_text = ", ".join(f"{v:g}" for v in x)
    table = Table(title=f"{literal(robot.name)}: IK at pose {literal(pose_text)}")
    for col in ("cable", "length [m]", "swivel [deg]", "wrap [deg]", "limits [m]"):
        table.add_column(literal(col), justify="right")
    for i in range(robot.n_cables):
        lo, hi = robot.length_limits[i]
        table.add_row(
            f"{i:d}",
            f"{d.lengths[i]:.6f}",
            f"{math.degrees(d.swivel_angles[i]):.3f}",
            f"{math.degrees(d.wrap_angles[i]):.3f}",
            f"[{lo:g}, {hi:g}]",
        )
    out.print(table)
    if not d.within_limits:
        console.print("[yellow]warning: some cable lengths are outside their limits[/yellow]")
