"""``cableref pattern print|suggest``: the target a user prints, at true scale, and which one to
print for a camera at a distance."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from cableref.base.errors import VisionError
from cableref.cli._common import JsonOpt, checked_number, console, literal, out, print_json

if TYPE_CHECKING:
    from cableref.sim.advice import Advice

pattern_app = typer.Typer(
    help="The printed target: a true-scale sheet (SVG, PDF) and which pattern suits a camera.",
    no_args_is_help=True,
)

SheetOpt = Annotated[
    str, typer.Option("--sheet", help="Paper: A5 to A0, letter, legal, tabloid, or WxH in mm.")
]


@pattern_app.command("print")
def print_cmd(
    spec: Annotated[
        str, typer.Argument(help="Pattern spec, e.g. chessboard:9x6:26.1, apriltag-grid:4x3:50:15.")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="FILE.svg or FILE.pdf.")],
    sheet: SheetOpt = "A4",
    json_out: JsonOpt = False,
) -> None:
    """Write the pattern at true scale on a sheet: its spec, a 100 mm scale bar and the quiet
    zone printed on it (print at 100 %, "actual size")."""
    from cableref.vision import Pattern
    from cableref.vision.printing import write

    pat = Pattern.parse(spec)
    try:
        lay = write(pat, output, sheet)
    except OSError as exc:
        raise VisionError(f"-o {output}: cannot write ({exc.strerror or exc})") from None
    info = {
        "spec": pat.canonical_spec,
        "output": str(output),
        "sheet": lay.sheet.name,
        "width_mm": lay.sheet.width_mm,
        "height_mm": lay.sheet.height_mm,
        "rects": int(lay.rects.shape[0]),
    }
    if json_out:
        print_json(info)
        return
    console.print(
        f"wrote {literal(output)}: {literal(pat.canonical_spec)} on {literal(lay.sheet.name)} "
        f"({lay.sheet.width_mm:g} x {lay.sheet.height_mm:g} mm); print at 100 %, then check the "
        "100 mm scale bar with a ruler",
        highlight=False,
        soft_wrap=True,
    )


@pattern_app.command("suggest")
def suggest_cmd(
    distance: Annotated[
        float, typer.Option("--distance-m", "--distance", help="Camera to pattern distance (m).")
    ],
    camera_file: Annotated[
        Path | None,
        typer.Option("--camera", help="Camera file (TOML, ROS YAML, OpenCV); or --camera-preset."),
    ] = None,
    camera_preset: Annotated[
        str | None,
        typer.Option(
            "--camera-preset",
            help="paper: the paper's 640x480 camera and its image quality (noise 6, blur 1.5 px, "
            "JPEG 40), for what --camera does not say.",
        ),
    ] = None,
    pattern: Annotated[
        str | None, typer.Option("--pattern", help="Judge this spec only (refused: exit 2).")
    ] = None,
    sheet: SheetOpt = "A4",
    noise_std: Annotated[
        float | None, typer.Option("--noise-std", help="Image noise (grey levels, 1 sigma).")
    ] = None,
    blur_px: Annotated[float | None, typer.Option("--blur-px", help="Optical blur (px).")] = None,
    jpeg_quality: Annotated[
        int | None, typer.Option("--jpeg-quality", help="JPEG quality of the stream (1-100).")
    ] = None,
    frames: Annotated[int, typer.Option("--frames", help="Rendered frames per pose set.")] = 10,
    json_out: JsonOpt = False,
) -> None:
    """Which pattern and size to print for a camera at a distance, from the pose sensor's
    repeatability measured on frames rendered with that camera; a board the camera cannot resolve
    is refused."""
    from cableref.sim import advice
    from cableref.sim.camera_presets import PAPER_SIM, preset_camera
    from cableref.vision import Camera

    checked_number("--distance-m", distance, 0.05, 100.0)
    checked_number("--frames", frames, 3, 200)
    if camera_preset not in (None, "default", "paper"):
        raise VisionError(f"--camera-preset: must be default or paper, got {camera_preset!r}")
    paper = camera_preset == "paper"
    if camera_file is not None:
        cam = Camera.from_file(camera_file)
    elif paper:
        c = preset_camera("paper")
        assert c is not None
        cam = c
    else:
        raise VisionError("--camera: a camera file is needed (or --camera-preset paper)")
    noise = float(PAPER_SIM["noise_std"]) if paper else 1.5
    blur = float(PAPER_SIM["blur_px"]) if paper else 1.5
    quality = int(PAPER_SIM["jpeg_quality"]) if paper else 85
    if noise_std is not None:
        noise = checked_number("--noise-std", noise_std, 0.0, 100.0)
    if blur_px is not None:
        blur = checked_number("--blur-px", blur_px, 0.0, 20.0)
    if jpeg_quality is not None:
        quality = int(checked_number("--jpeg-quality", jpeg_quality, 1, 100))
    look = {"noise_std": noise, "blur_px": blur, "jpeg_quality": quality}
    advice.check_distance(cam, distance)
    specs = [pattern] if pattern is not None else advice.candidates(cam, distance, sheet)
    results = [
        advice.measure(
            cam, s, distance, frames=frames, noise_std=noise, blur_px=blur, jpeg_quality=quality
        )
        for s in specs
    ]
    top = advice.best(results)
    if json_out:
        print_json(
            {
                "distance_m": distance,
                "image_size": list(cam.image_size),
                "image": look,
                "candidates": [a.to_dict() for a in results],
                "suggested": None if top is None else top.spec,
            }
        )
    else:
        _table(results, distance, top)
    if top is None:
        why = "; ".join(f"{a.spec}: {a.refused}" for a in results)
        raise VisionError(
            f"the camera cannot resolve {'it' if pattern else 'any'} at {distance:g} m: {why}"
        )


def _table(results: list[Advice], distance: float, top: Advice | None) -> None:
    t = Table(title=f"patterns at {distance:g} m (rendered with this camera)")
    for col in ("pattern", "feature [px]", "found", "sigma [mm]", "sigma [deg]", "verdict"):
        t.add_column(literal(col), overflow="fold")
    for a in results:
        verdict = "suggested" if a is top else ("refused" if a.refused else "usable")
        t.add_row(
            literal(a.spec),
            f"{a.feature_px:.1f}",
            f"{a.found - a.wrong:d}/{a.frames:d}",
            "" if a.sigma_mm != a.sigma_mm else f"{a.sigma_mm:.4f}",
            "" if a.sigma_deg != a.sigma_deg else f"{a.sigma_deg:.4f}",
            literal(verdict),
        )
    out.print(t)
    for a in results:
        if a.refused:
            out.print(f"refused {literal(a.spec)}: {literal(a.refused)}", soft_wrap=True)
    if top is not None:
        out.print(
            f"print {literal(top.spec)} (cableref pattern print {literal(top.spec)} -o FILE.svg)",
            soft_wrap=True,
        )
