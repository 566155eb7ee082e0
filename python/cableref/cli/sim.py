"""``cableref sim ...``: the simulated PLC (registered in :mod:`cableref.cli`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer

from cableref.base.errors import InputError
from cableref.base.signals import Interrupted
from cableref.cli._common import CellOpt, CellOrNoneOpt, JsonOpt, print_json

#: The camera port of ``sim serve --cell``: fixed, so that the ``camera.source`` URL of a cell
#: file written against it stays valid across restarts (a free port changed at every start).
DEFAULT_CAMERA_PORT = 8181

#: ``--seconds`` at most a week: a bound, not a limit anyone meets (without it: until Ctrl-C).
MAX_SERVE_S = 7 * 86_400.0

sim_app = typer.Typer(
    help="Simulated cell: the simulated PLC serving ADS on loopback (as TwinCAT 3.1 does).",
    no_args_is_help=True,
)


@sim_app.command("serve")
def serve_cmd(
    robot_file: Annotated[
        Path | None, typer.Option("--robot", help="Robot file (TOML) of the nominal robot.")
    ] = None,
    cell_file: CellOrNoneOpt = None,
    perturbed: Annotated[
        bool,
        typer.Option(
            "--perturbed",
            help="With --cell: apply the cell's perturbation first (\\[sim] drift_mm / drift_deg, "
            "else the demos' seeded one), to reference against a target recorded before.",
        ),
    ] = False,
    camera_port: Annotated[
        int,
        typer.Option(
            "--camera-port",
            help="With --cell: HTTP port of the camera; the default stays the same across "
            "restarts, so a cell file's camera URL stays valid (0: any free port).",
        ),
    ] = DEFAULT_CAMERA_PORT,
    seconds: Annotated[
        float | None, typer.Option(help="Stop after this many seconds (default: until Ctrl-C).")
    ] = None,
    ip: Annotated[str, typer.Option(help="IP address to listen on.")] = "127.0.0.1",
    ams_net_id: Annotated[
        str,
        typer.Option(
            "--ams-net-id",
            help="The PLC's AMS net id (the cell's); requests to any other are refused with "
            "ADS error 0x7, as a TwinCAT router refuses them.",
        ),
    ] = "127.0.0.1.1.1",
    ams_port: Annotated[
        int,
        typer.Option(
            "--ams-port", help="The PLC runtime's AMS port; any other is refused with 0x6."
        ),
    ] = 851,
    json_out: JsonOpt = False,
) -> None:
    r"""Run the simulated PLC (ADS port 48898); print its address.

    With --robot: a recording plant (the PLC consumes set-points, nothing
    moves). With --cell: the whole simulated cell of the cell file behind the
    real I/O path: the PLC drives the true robot, the simulated camera is
    served as MJPEG over HTTP, the true platform starts at the \[sim] target
    pose. Use it from another shell with a copy of the cell file that says

        controller = "ads"
        \[ads]
        ams_net_id = "127.0.0.1.1.1"   # as printed
        ams_port = 851
        ip_address = "127.0.0.1"
        mode = "pose"                  # or "cables"
        \[camera]
        source = "http://127.0.0.1:8181/stream.mjpg"   # as printed

    and run `cableref target record` against it; restart this command with
    --perturbed and run `cableref reference`. With --json the address is
    printed as one JSON object as soon as the servers listen; the counters go
    to stderr when it stops.
    """
    from cableref.plc.simplc import RecordingPlant, SimulatedPlc
    from cableref.robot import Robot

    if seconds is not None and not 0 <= seconds <= MAX_SERVE_S:
        raise InputError(f"--seconds: must be in [0, {MAX_SERVE_S:g}], got {seconds:g}")
    if not 0 <= camera_port <= 65535:
        raise InputError(f"--camera-port: must be in 0..65535, got {camera_port}")
    if not 1 <= ams_port <= 65535:
        raise InputError(f"--ams-port: must be in 1..65535, got {ams_port}")
    from cableref.plc.ams.protocol import parse_net_id

    try:
        parse_net_id(ams_net_id)
    except ValueError:
        raise InputError(
            f"--ams-net-id: {ams_net_id!r} is not an AMS net id (six numbers 0..255, "
            "e.g. 127.0.0.1.1.1)"
        ) from None
    ams = (ams_net_id, ams_port)
    if cell_file is not None:
        if robot_file is not None:
            raise InputError("--robot: not with --cell (the cell file names its robot)")
        _serve_cell(cell_file, seconds, ip, camera_port, perturbed, json_out, ams)
        return
    if robot_file is None:
        raise InputError("--robot: a robot file is required")
    robot = Robot.from_toml(robot_file)
    plant = RecordingPlant(robot.ik([0.0] * 6))
    plc = SimulatedPlc(robot, plant, ip_address=ip, ams_net_id=ams[0], ams_port=ams[1])
    startup = _say_startup(plc)
    info = {
        "startup": startup,
        "robot": robot.name,
        "ip_address": plc.ip_address,
        "tcp_port": plc.port,
        "ams_net_id": plc.ams_net_id,
        "ams_port": plc.ams_port,
        "boot_id": plc.boot_id,
    }
    with plc:
        # the address once it listens (a client waits for it), the counters when it stops
        if json_out:
            print_json(info)
        else:
            typer.echo(
                f"simulated PLC for {robot.name} on {plc.ip_address}:{plc.port} "
                f"(AMS {plc.ams_net_id}:{plc.ams_port}); Ctrl-C to stop",
                err=True,
            )
        spent = _wait(seconds)
        typer.echo(
            f"stopped after {spent} s: {plc.cycles} cycles, {plant.count} set-points", err=True
        )


def _say_startup(plc: Any) -> dict[str, Any]:
    """What making the PLC cost; a cold start (the project parsed and translated, not taken
    from the cache) is said on stderr with its cost."""
    cost = plc.fb.startup
    if cost is None:
        return {}
    if not cost.cached:
        typer.echo(
            f"simulated PLC: a cold start, {cost.seconds:.1f} s to translate the TwinCAT project "
            f"({cost.parsed_files} files parsed by blark); the next start takes it from "
            f"{cost.entry.parent if cost.entry else 'the cache'}",
            err=True,
        )
    return {"cached": cost.cached, "seconds": round(cost.seconds, 3)}


def _wait(seconds: float | None) -> float:
    """Sleep until ``seconds`` have passed or Ctrl-C; returns the time spent."""
    t0 = time.monotonic()
    try:
        while seconds is None or time.monotonic() - t0 < seconds:
            time.sleep(min(0.1, seconds or 0.1))
    except (KeyboardInterrupt, Interrupted):
        pass
    return round(time.monotonic() - t0, 3)


def _serve_cell(
    cell_file: Path,
    seconds: float | None,
    ip: str,
    camera_port: int,
    perturbed: bool,
    json_out: bool,
    ams: tuple[str, int],
) -> None:
    """``sim serve --cell``: the simulated cell behind ADS and MJPEG until Ctrl-C / ``seconds``."""
    import numpy as np

    from cableref.app.cell import load_cell
    from cableref.app.runtime import default_perturbation, perturb
    from cableref.base.clock import RealClock
    from cableref.sim.cell import SimCell
    from cableref.sim.network import serve_cell

    cfg = load_cell(cell_file)
    cell = SimCell(cfg, RealClock())
    s = cfg.sim
    cell.place_true(np.r_[s.target_position_m, np.radians(s.target_orientation_deg)])
    if perturbed:  # before serving: the PLC starts at the perturbed commanded pose
        perturb(cell.drift, cell.controller, cfg.mounting, *default_perturbation(cfg), cfg.limits)
    with serve_cell(
        cell, ip_address=ip, camera_port=camera_port, ams_net_id=ams[0], ams_port=ams[1]
    ) as net:
        info = net.info()
        info["perturbed"] = perturbed
        info["ads"] = {**net.address, "mode": "pose"}
        if json_out:
            print_json(info)
        else:
            typer.echo(
                f"simulated cell {cfg.name!r} ({cell.nominal.name}): ADS on {info['ip_address']}:"
                f"{info['tcp_port']} (AMS {info['ams_net_id']}:{info['ams_port']}), camera "
                f"{info['camera_url']}; Ctrl-C to stop"
            )
        spent = _wait(seconds)
        frames = net.camera_server.stats()["frames"]
        typer.echo(
            f"stopped after {spent} s: {net.plc.cycles} cycles, {net.plant.count} set-points, "
            f"{frames} frames",
            err=True,
        )


@sim_app.command("statics")
def statics_cmd(
    cell_file: CellOpt,
    pose: Annotated[
        tuple[float, float, float, float, float, float],
        typer.Option(
            "--pose",
            help="Commanded pose x y z a b c (m, and rad unless --deg).",
            show_default=False,
        ),
    ],
    deg: Annotated[bool, typer.Option("--deg", help="a, b, c of --pose in degrees.")] = False,
    ideal: Annotated[
        bool,
        typer.Option(
            "--ideal",
            help="Without the cell's seeded geometric errors (anchors, pulley radii, length "
            "offsets): the physics alone.",
        ),
    ] = False,
    json_out: JsonOpt = False,
) -> None:
    r"""The cell's plant (\[sim] plant) at one commanded pose: the nominal lengths, the true
    pose they give, the error in mm and deg, each cable's tension (N) and sag (mm), the
    platform's lowest eigenfrequencies."""
    import dataclasses
    import math

    from rich.console import Console
    from rich.table import Table

    from cableref.app.cell import load_cell
    from cableref.cli._common import literal
    from cableref.sim.statics_report import statics_report

    x = list(pose)
    if any(not math.isfinite(v) for v in x):
        raise InputError("--pose: every value must be a finite number")
    if deg:
        x[3:] = [math.radians(v) for v in x[3:]]
    cfg = load_cell(cell_file)
    if ideal:
        sim = dataclasses.replace(
            cfg.sim, anchor_sigma_mm=0.0, pulley_radius_sigma_mm=0.0, length_offset_sigma_mm=0.0
        )
        cfg = dataclasses.replace(cfg, sim=sim)
    rep = statics_report(cfg, x)
    if json_out:
        print_json(rep)
        return
    con = Console()
    mm = ", ".join(f"{v:+.3f}" for v in rep["error_mm"])
    deg_text = ", ".join(f"{v:+.4f}" for v in rep["error_deg"])
    con.print(
        f"{literal(rep['robot'])}, plant {literal(rep['plant'])}: true pose off the commanded "
        f"by {literal(mm)} mm, {literal(deg_text)} deg ({rep['solve_ms']:.2f} ms)"
    )
    table = Table("cable", "commanded (m)", "tension (N)", "sag (mm)")
    for i, length in enumerate(rep["commanded_lengths_m"]):
        t = "-" if rep["tension_n"] is None else f"{rep['tension_n'][i]:.1f}"
        sag = "-" if rep["sag_mm"] is None else f"{rep['sag_mm'][i]:.3f}"
        slack = " (slack)" if i in rep["slack_cables"] else ""
        table.add_row(f"{i:d}", f"{length:.6f}", literal(t + slack), literal(sag))
    con.print(table)
    if rep["eigenfrequencies_hz"] is not None:
        freqs = ", ".join(f"{f:.2f}" for f in rep["eigenfrequencies_hz"])
        con.print(f"eigenfrequencies: {literal(freqs)} Hz")
