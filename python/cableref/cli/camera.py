"""``cableref camera ...``: the camera sub-commands (registered in :mod:`cableref.cli`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cableref.base.errors import InputError
from cableref.cli._common import print_json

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
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Measure a camera: fps, a latency estimate, resolution, reconnects, dropped parts.

    Credentials: in the URL or in CABLEREF_CAMERA_USER / CABLEREF_CAMERA_PASSWORD; never printed.
    """
    from cableref.camera import open_source
    from cableref.camera.probe import probe

    if not 0.0 < timeout <= 600.0:
        raise InputError(f"--timeout: must be in (0, 600] s, got {timeout:g}")
    with open_source(url, timeout=timeout) as source:
        result = probe(source, seconds=seconds, snapshot=snapshot, frame_timeout=timeout)
    if json_out:
        print_json(result)
        return
    from rich.console import Console
    from rich.table import Table

    iv = result["interval_ms"]
    table = Table(title=f"camera {result['source']}", show_header=False)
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
        table.add_row(name, value)
    Console().print(table)
