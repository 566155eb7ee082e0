"""``cableref camera ...``: the camera sub-commands (registered in :mod:`cableref.cli`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cableref.base.errors import InputError
from cableref.base.files import check_writable
from cableref.cli._common import CellOpt, FastOpt, JsonOpt, literal, print_json

camera_app = typer.Typer(
    help="Camera sources: probe an MJPEG URL, a device, a video file or a recorded folder.",
    no_args_is_help=True,
)


def _fmt(value: Any, unit: str = "", digits: int = 1) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


@camera_app.command("probe")
def probe_cmd(
    url: Annotated[
        str,
        typer.Argument(
            help="http(s):// MJPEG URL, device index, rtsp:// URL, video file, folder or glob."
        ),
    ],
    seconds: Annotated[float, typer.Option(help="How long to read frames.")] = 5.0,
    snapshot: Annotated[
        Path | None, typer.Option(help="Save the last frame to this file (.jpg, .png).")
    ] = None,
    timeout: Annotated[
        float, typer.Option(help="Seconds to wait for a frame / before a stall counts.")
    ] = 5.0,
    json_out: JsonOpt = False,
) -> None:
    """Measure a camera: fps, a latency estimate, resolution, reconnects, dropped parts.

    Credentials: in the URL or in CABLEREF_CAMERA_USER / CABLEREF_CAMERA_PASSWORD; never printed.
    """
    from cableref.camera import open_source
    from cableref.camera.probe import probe

    if not 0.0 < timeout <= 600.0:
        raise InputError(f"--timeout: must be in (0, 600] s, got {timeout:g}")
    if snapshot is not None:  # before the camera is opened and read for seconds
        check_writable(snapshot, "snapshot")
    with open_source(url, timeout=timeout) as source:
        result = probe(source, seconds=seconds, snapshot=snapshot, frame_timeout=timeout)
    if json_out:
        print_json(result)
        return
    from rich.console import Console
    from rich.table import Table

    iv = result["interval_ms"]
    table = Table(title=f"camera {literal(result['source'])}", show_header=False)
    table.add_column("what")
    table.add_column("value", justify="right")
    rows = [
        ("resolution", f"{result['width']} x {result['height']}"),
        ("frames read", f"{result['frames']} in {result['seconds']:.1f} s"),
        ("fps (read)", _fmt(result["fps"])),
        ("fps (camera)", _fmt(result["camera_fps"])),
        ("first frame", _fmt(result["first_frame_s"], " s", 3)),
        ("latency (camera stamp)", _fmt(result["latency_s"], " s", 3)),
        (
            "interval mean / p95 / max",
            f"{_fmt(iv['mean'])} / {_fmt(iv['p95'])} / {_fmt(iv['max'])} ms",
        ),
        ("reconnects", str(result["reconnects"])),
        ("dropped parts", str(result["dropped_parts"])),
        ("bytes", str(result["bytes"])),
    ]
    if result["snapshot"]:
        rows.append(("snapshot", result["snapshot"]))
    if result["last_error"]:
        rows.append(("last error", str(result["last_error"])))
    for name, value in rows:
        table.add_row(literal(name), literal(value))
    Console().print(table)


@camera_app.command("latency")
def latency_cmd(
    cell: CellOpt,
    probe_mm: Annotated[
        float,
        typer.Option(
            "--probe-mm",
            help="Size of the probe move (mm; saturated at procedure.saturation_position_mm).",
        ),
    ] = 2.0,
    axis: Annotated[str, typer.Option("--axis", help="Axis of H_O to probe along: x, y or z.")] = (
        "x"
    ),
    repeat: Annotated[
        int, typer.Option("--repeat", help="Probe moves out and back, each timed.")
    ] = 3,
    probe_s: Annotated[
        float, typer.Option("--probe-s", help="Least duration of each probe move (s).")
    ] = 1.0,
    write: Annotated[
        bool,
        typer.Option(
            "--write/--no-write",
            help="Store the median as \\[camera] latency_ms in the cell file (atomically, the rest "
            "of the file unchanged).",
        ),
    ] = True,
    fast: FastOpt = True,
    json_out: JsonOpt = False,
) -> None:
    r"""Measure how long the camera's image lags behind the platform, and store it in the cell.

    Small probe moves of the cell's controller along an axis of H_O and back (each checked
    against the limits before anything moves; the controller is halted on every error and on
    Ctrl-C), timed in the image. Prints the latency (the median, with its spread over the moves)
    and writes it as \[camera] latency_ms, which settle_mode "still" (--settle still) waits
    before it counts a frame.
    """
    from rich.console import Console

    from cableref.app.cell import load_cell
    from cableref.app.latency import cell_latency

    err = Console(stderr=True)
    cfg = load_cell(cell)

    def said(line: str) -> None:
        if not json_out:
            err.print(line, markup=False, highlight=False, soft_wrap=True)

    out = cell_latency(
        cfg,
        fast=fast,
        probe_mm=probe_mm,
        axis=axis,
        repeats=repeat,
        probe_s=probe_s,
        write=write,
        progress=said,
    )
    if json_out:
        print_json(out)
        return
    sat = " (saturated)" if out["saturated"] else ""
    Console().print(
        f"camera latency {out['latency_ms']:.1f} ms, spread {out['spread_ms']:.1f} ms "
        f"(min {out['min_ms']:.1f}, max {out['max_ms']:.1f}) over {len(out['samples_ms'])} probe "
        f"moves of {out['probe_mm']:g} mm{sat} along {out['axis']} ({out['move_s']:.2f} s each)",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    w = out["written"]
    if w is None:
        Console().print("not written (--no-write)", markup=False, highlight=False, soft_wrap=True)
    else:
        Console().print(
            f"wrote {w['key']} into {w['file']}: {w['line']}",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
