"""``cableref calibrate`` and ``cableref pose`` (registered in :mod:`cableref.cli`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from cableref.base.errors import VisionError
from cableref.cli._common import out, print_json


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def calibrate(
    images: Annotated[list[Path], typer.Argument(help="Calibration views (image files).")],
    pattern: Annotated[
        str,
        typer.Option(
            "--pattern",
            help="Pattern spec: 'chessboard:9x6:26.1' (inner corners, square mm) or "
            "'charuco:5x7:40:20:DICT_6X6_250' (squares, square mm, marker mm, dictionary).",
        ),
    ],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Camera file to write (TOML).")
    ] = Path("camera.toml"),
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write a PNG of per-view errors and coverage.")
    ] = None,
    detector: Annotated[
        str, typer.Option(help="Chessboard detector: 'classic' (with cornerSubPix) or 'sb'.")
    ] = "classic",
    subpix_window: Annotated[
        int, typer.Option(help="cornerSubPix window (11 means 11x11, as in OpenCV's tutorial).")
    ] = 11,
    fix_aspect_ratio: Annotated[
        bool, typer.Option("--fix-aspect-ratio", help="Fix fx = fy (CALIB_FIX_ASPECT_RATIO).")
    ] = False,
    release_object: Annotated[
        bool,
        typer.Option(
            "--release-object", help="calibrateCameraRO: refine the printed board's geometry too."
        ),
    ] = False,
    outlier_factor: Annotated[
        float,
        typer.Option(help="Leave out views above this many times the median RMS (0: keep all)."),
    ] = 3.0,
) -> None:
    """Calibrate a camera from views of a chessboard or ChArUco board; write camera.toml."""
    from cableref.vision.calibrate import calibrate as run_calibration
    from cableref.vision.pattern import Pattern

    pat = Pattern.parse(pattern)
    if detector not in ("classic", "sb"):
        raise VisionError(f"--detector: {detector!r} is not 'classic' or 'sb'")
    if subpix_window < 1:
        raise VisionError(f"--subpix-window: must be >= 1, got {subpix_window}")
    result = run_calibration(
        [str(p) for p in images],
        pat,
        detector=None if pat.kind == "charuco" else detector,  # type: ignore[arg-type]
        subpix_window=subpix_window if pat.kind == "chessboard" else None,
        fix_aspect_ratio=fix_aspect_ratio,
        release_object=release_object,
        outlier_factor=outlier_factor if outlier_factor > 0 else None,
        plot=plot,
    )
    result.camera.to_toml(output)
    if json_out:
        d = result.to_dict()
        d["output"] = str(output)
        if plot is not None:
            d["plot"] = str(plot)
        print_json(d)
        return
    cam = result.camera
    out.print(f"calibrated {len(result.used)} of {len(images)} views with {pat}")
    out.print(f"  fx = {cam.fx:.3f}  fy = {cam.fy:.3f}  cx = {cam.cx:.3f}  cy = {cam.cy:.3f} px")
    out.print("  dist = [" + ", ".join(f"{v:.5g}" for v in cam.dist_coeffs) + "]")
    out.print(f"  RMS = {result.rms_px:.4f} px")
    if result.missing:
        out.print("  pattern not found in: " + ", ".join(result.missing))
    if result.outliers:
        out.print(
            "  left out as outliers: "
            + ", ".join(f"{n} ({e:.3f} px)" for n, e in result.outliers.items())
        )
    out.print(f"  wrote {output}" + (f" and {plot}" if plot is not None else ""))


def pose(
    images: Annotated[list[Path], typer.Argument(help="Images to measure.")],
    camera: Annotated[
        Path, typer.Option("--camera", help="camera.toml or an OpenCV calibration file.")
    ],
    pattern: Annotated[
        str, typer.Option("--pattern", help="Pattern spec, e.g. 'chessboard:9x6:26.1'.")
    ],
    method: Annotated[
        str, typer.Option(help="PnP: 'iterative' or 'ippe' (IPPE refined by LM).")
    ] = "iterative",
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Pose of the pattern in each image (pattern to camera, T_cw); found false if absent."""
    from rich.table import Table

    from cableref.vision._image import load_gray
    from cableref.vision.camera_model import Camera
    from cableref.vision.pattern import Pattern
    from cableref.vision.pose import PoseSensor

    pat = Pattern.parse(pattern)
    cam = Camera.from_file(camera)
    if method not in ("iterative", "ippe"):
        raise VisionError(f"--method: {method!r} is not 'iterative' or 'ippe'")
    sensor = PoseSensor(cam, pat, method=method)  # type: ignore[arg-type]
    results: list[dict[str, Any]] = []
    for p in images:
        gray = load_gray(p)
        try:
            m = sensor.measure(gray)
        except VisionError as exc:
            raise VisionError(f"{p}: {exc}") from None
        if m is None:
            results.append({"image": str(p), "found": False, "T_cw": None})
            continue
        euler_ok = bool(np.all(np.isfinite(m.covariance)))
        results.append(
            {
                "image": str(p),
                "found": True,
                "T_cw": m.T_cw.tolist(),
                "reprojection_rms_px": m.reprojection_rms_px,
                "n_corners": m.n_corners,
                "t_mm": (m.t * 1000.0).tolist(),
                "std_mm": [_finite(v) for v in m.std_mm] if euler_ok else None,
                "std_deg": [_finite(v) for v in m.std_deg] if euler_ok else None,
            }
        )
    if json_out:
        print_json({"camera": str(camera), "pattern": str(pat), "images": results})
        return
    table = Table(title=f"pose of {pat} (pattern in camera frame)")
    for col in ("image", "found", "x [mm]", "y [mm]", "z [mm]", "rms [px]", "corners"):
        table.add_column(col, justify="right")
    for r in results:
        if not r["found"]:
            table.add_row(r["image"], "no", "", "", "", "", "")
            continue
        x, y, z = r["t_mm"]
        table.add_row(
            r["image"],
            "yes",
            f"{x:.2f}",
            f"{y:.2f}",
            f"{z:.2f}",
            f"{r['reprojection_rms_px']:.3f}",
            str(r["n_corners"]),
        )
    out.print(table)
