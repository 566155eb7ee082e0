"""``cableref sim ...``: the simulated PLC (registered in :mod:`cableref.cli`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

sim_app = typer.Typer(
    help="Simulated cell: the simulated PLC on the pyads test server (ADS on loopback).",
    no_args_is_help=True,
)


@sim_app.command("serve")
def serve_cmd(
    robot_file: Annotated[
        Path | None, typer.Option("--robot", help="Robot file (TOML) of the nominal robot.")
    ] = None,
    seconds: Annotated[
        float | None, typer.Option(help="Stop after this many seconds (default: until Ctrl-C).")
    ] = None,
    ip: Annotated[str, typer.Option(help="IP address to listen on.")] = "127.0.0.1",
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Run the simulated PLC (ADS port 48898) with a recording plant; print its address."""
    from cableref.cli import print_json
    from cableref.errors import CablerefError
    from cableref.plc.simplc import RecordingPlant, SimulatedPlc
    from cableref.robot import Robot

    # --- where the cell goes: `--cell CELL.toml` (robot, true robot, camera) will build the
    # plant and the camera server from the cell config; until then the plant is a RecordingPlant.
    if robot_file is None:
        raise CablerefError("--robot: a robot file is required")
    robot = Robot.from_toml(robot_file)
    plant = RecordingPlant(robot.ik([0.0] * 6))
    if seconds is not None and not seconds >= 0:
        raise CablerefError(f"--seconds: must be >= 0, got {seconds}")
    plc = SimulatedPlc(robot, plant, ip_address=ip)
    info = {
        "robot": robot.name,
        "ip_address": plc.ip_address,
        "tcp_port": plc.port,
        "ams_net_id": plc.ams_net_id,
        "ams_port": plc.ams_port,
        "boot_id": plc.boot_id,
    }
    with plc:
        if not json_out:
            typer.echo(
                f"simulated PLC for {robot.name} on {plc.ip_address}:{plc.port} "
                f"(AMS {plc.ams_net_id}:{plc.ams_port}); Ctrl-C to stop",
                err=True,
            )
        t0 = time.monotonic()
        try:
            while seconds is None or time.monotonic() - t0 < seconds:
                time.sleep(min(0.1, seconds or 0.1))
        except KeyboardInterrupt:
            pass
        info["cycles"] = plc.cycles
        info["set_points"] = plant.count
        info["seconds"] = round(time.monotonic() - t0, 3)
    if json_out:
        print_json(info)
    else:
        typer.echo(
            f"stopped after {info['seconds']} s: {info['cycles']} cycles, "
            f"{info['set_points']} set-points"
        )
