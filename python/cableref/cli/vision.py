"""``cableref calibrate``, ``cableref pose`` and ``cableref vision homography`` (registered in
:mod:`cableref.cli`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from cableref.base.errors import StorageError, VisionError
from cableref.base.files import check_writable, keep_elsewhere
from cableref.cli._common import JsonOpt, checked_number, console, literal, out, print_json

#: The largest ``--subpix-window``: cornerSubPix's window is a few squares' worth of pixels at
#: most (OpenCV's tutorial: 11); larger ones fail inside OpenCV on any real image.
MAX_SUBPIX_WINDOW = 99
#: The largest ``--outlier-factor`` (a view that many times the median RMS is left out; 0 keeps
#: every view, and below 1 would leave out most views).
MAX_OUTLIER_FACTOR = 1000.0
#: The largest ``--still-px``: a board that moves by more than this is not still.
MAX_STILL_PX = 1000.0


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def calibrate(
    images: Annotated[
        list[Path] | None,
        typer.Argument(help="Calibration views (image files); or give --source instead."),
    ] = None,
    pattern: Annotated[
        str,
        typer.Option(
            "--pattern",
            help="Pattern spec: 'chessboard:9x6:26.1' (inner corners, square mm) or "
            "'charuco:5x7:40:20:DICT_6X6_250' (squares, square mm, marker mm, dictionary), "
            "'chessboard-sb:9x6:26.1' or 'apriltag-grid:4x3:50:15' (tags, tag mm, gap mm).",
        ),
    ] = "",
    source: Annotated[
        str | None,
        typer.Option(
            "--source",
            help="Calibrate live: an MJPEG URL (http://...), a device (0), a folder or glob of "
            "frames, a video file, or 'sim' (a simulated board in front of a simulated camera). "
            "Views are taken when the board is still and new, until the coverage is complete.",
        ),
    ] = None,
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="Camera file to write: .toml (cableref), .yaml (ROS camera_info) or .ini "
            "(ROS's INI format).",
        ),
    ] = Path("camera.toml"),
    camera_name: Annotated[
        str,
        typer.Option(
            help="The camera_name of a ROS file (.yaml, .ini): the name the camera's driver "
            "uses (ROS's camera_info_manager warns 'does not match' on another); letters, "
            "digits and _.",
        ),
    ] = "camera",
    json_out: JsonOpt = False,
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
    views: Annotated[
        int | None,
        typer.Option("--views", help="--source: stop at this many views, covered or not."),
    ] = None,
    min_views: Annotated[
        int, typer.Option(help="--source: views needed besides complete coverage.")
    ] = 10,
    still_frames: Annotated[
        int,
        typer.Option(help="--source: detections the board must be still over (1: every frame)."),
    ] = 3,
    still_px: Annotated[
        float, typer.Option(help="--source: largest corner motion over them that is 'still' [px].")
    ] = 0.5,
    timeout: Annotated[
        float, typer.Option(help="--source: give up after this many seconds [s].")
    ] = 300.0,
    save_views: Annotated[
        Path | None,
        typer.Option(help="--source: also save the views taken as PNG files in this folder."),
    ] = None,
) -> None:
    """Calibrate a camera from views of a chessboard, ChArUco board or AprilTag grid; write the
    camera file.

    With image files, every file is a view.

    With --source, views are taken as ROS's camera_calibration takes them (still and new).

    It stops when the x, y, size and skew bars are full or --views N are in.
    """
    from cableref.vision.calibrate import calibrate as run_calibration
    from cableref.vision.camera_files import write_camera_file, written_format
    from cableref.vision.pattern import Pattern

    # Every output checked before the first view is taken: a capture is never thrown away.
    written_format(output, camera_name)  # the suffix, the folder, a ROS file's camera name
    check_writable(output, "camera file")
    if plot is not None:
        check_writable(plot, "plot")
    if not pattern:
        raise VisionError("--pattern: required, e.g. 'chessboard:9x6:25'")
    pat = Pattern.parse(pattern)
    if detector not in ("classic", "sb"):
        raise VisionError(f"--detector: {detector!r} is not 'classic' or 'sb'")
    if not 1 <= subpix_window <= MAX_SUBPIX_WINDOW:
        raise VisionError(
            f"--subpix-window: must be in 1..{MAX_SUBPIX_WINDOW} (pixels), got {subpix_window}"
        )
    if outlier_factor != 0 and not 1.0 <= outlier_factor <= MAX_OUTLIER_FACTOR:  # nan too
        raise VisionError(
            f"--outlier-factor: must be 0 (keep every view) or in [1, {MAX_OUTLIER_FACTOR:g}], "
            f"got {outlier_factor!r}"
        )
    checked_number("--still-px", still_px, 0.0, MAX_STILL_PX, lo_open=True, unit=" px")
    if bool(images) == (source is not None):
        raise VisionError("calibrate: give either image files or --source, not both or neither")
    # the spec's detector (chessboard-sb) or the kind's own (ChArUco, AprilTag grid) wins
    det = detector if pat.kind == "chessboard" and pat.detector is None else None
    window = subpix_window if pat.kind == "chessboard" else None
    live: dict[str, Any] | None = None
    inputs: list[Any]
    if source is not None:
        from cableref.app.calibrate_live import LiveSettings, capture_summary, check_enough

        settings = LiveSettings(
            max_views=views,
            min_views=min_views,
            still_frames=still_frames,
            still_px=still_px,
            timeout_s=timeout,
            detector=det,  # type: ignore[arg-type]
            subpix_window=window,
            save_dir=save_views,
        )
        settings.check()
        cap = _capture_live(source, pat, settings)
        check_enough(cap, settings)
        inputs, names = list(cap.images), list(cap.names)
        live = capture_summary(cap)
        live["source"] = _display_source(source)
    else:
        assert images is not None
        inputs, names = [str(p) for p in images], [Path(p).name for p in images]
    result = run_calibration(
        inputs,
        pat,
        detector=det,  # type: ignore[arg-type]
        subpix_window=window,
        fix_aspect_ratio=fix_aspect_ratio,
        release_object=release_object,
        outlier_factor=outlier_factor if outlier_factor > 0 else None,
        names=names,
        plot=plot,
    )
    try:
        fmt = write_camera_file(result.camera, output, camera_name)
    except OSError as exc:  # the disk filled during the calibration: keep the result
        raise StorageError(
            keep_elsewhere(
                lambda q: write_camera_file(result.camera, q, camera_name), output, "camera", exc
            )
        ) from None
    if json_out:
        d = result.to_dict()
        d["output"] = str(output)
        d["format"] = fmt
        if plot is not None:
            d["plot"] = str(plot)
        if live is not None:
            d["live"] = live
        print_json(d)
        return
    cam = result.camera
    out.print(f"calibrated {len(result.used)} of {len(inputs)} views with {pat}", markup=False)
    if live is not None and not live["coverage_complete"]:
        out.print(
            f"  coverage incomplete ({live['stop_reason']}): "
            + ", ".join(f"{k} {v * 100:.0f} %" for k, v in live["coverage"].items()),
            markup=False,
        )
    out.print(f"  fx = {cam.fx:.3f}  fy = {cam.fy:.3f}  cx = {cam.cx:.3f}  cy = {cam.cy:.3f} px")
    out.print("  dist = [" + ", ".join(f"{v:.5g}" for v in cam.dist_coeffs) + "]")
    out.print(f"  RMS = {result.rms_px:.4f} px")
    if result.missing:
        out.print("  pattern not found in: " + ", ".join(result.missing), markup=False)
    if result.outliers:
        out.print(
            "  left out as outliers: "
            + ", ".join(f"{n} ({e:.3f} px)" for n, e in result.outliers.items()),
            markup=False,
        )
    out.print(
        f"  wrote {output} ({fmt})" + (f" and {plot}" if plot is not None else ""), markup=False
    )


def _display_source(source: str) -> str:
    from cableref.camera.base import redact_url

    return redact_url(source) if "://" in source else source


def _capture_live(source: str, pat: Any, settings: Any) -> Any:
    """Open the source, take views with a live display on stderr (rich), close the source."""
    from rich.live import Live

    from cableref.app.calibrate_live import LiveState, capture_views
    from cableref.camera import open_source

    if source == "sim":
        from cableref.sim.calib_board import BoardSweep

        src: Any = BoardSweep(pat)
    else:
        src = open_source(source, timeout=settings.frame_timeout_s)
    shown = _display_source(source)

    def view(state: LiveState) -> Any:
        return _coverage_table(state, shown, settings.max_views)

    with src, Live(view(LiveState()), console=console, refresh_per_second=8) as display:

        def update(state: LiveState) -> None:
            if state.event == "view" and state.last_params is not None:
                x, y, size, skew = state.last_params
                display.console.print(
                    f"view {state.views:2d} taken: x {x:.2f}  y {y:.2f}  size {size:.2f}  "
                    f"skew {skew:.2f}",
                    markup=False,
                    highlight=False,
                )
            display.update(view(state))

        cap = capture_views(src, pat, settings, on_update=update)
        display.update(view(cap.state))
    console.line()  # the live table ends without a newline when stderr is not a terminal
    console.print(
        f"stopped ({cap.stop_reason}) after {cap.state.elapsed_s:.0f} s: "
        f"{len(cap.images)} views of {cap.state.frames} frames",
        markup=False,
        highlight=False,
    )
    return cap


def _coverage_table(state: Any, source: str, max_views: int | None) -> Any:
    """ROS camera_calibration's bars: x, y, size, skew (green when full), the view count."""
    from rich.progress_bar import ProgressBar
    from rich.table import Table

    from cableref.vision.coverage import PARAM_NAMES

    table = Table.grid(padding=(0, 1))
    table.add_column(justify="right")
    table.add_column(width=30)
    table.add_column(justify="right")
    for name, value in zip(PARAM_NAMES, state.progress, strict=True):
        done = value >= 1.0
        bar = ProgressBar(
            total=1.0,
            completed=min(value, 1.0),
            width=30,
            complete_style="green" if done else "yellow",
            finished_style="green",
        )
        table.add_row(literal(name), bar, f"{value * 100:3.0f} %")
    if not state.found:
        board = "[red]board not found[/red]"
    elif state.still:
        board = "[green]still[/green]"
    else:
        board = f"[yellow]moving ({state.motion_px:.1f} px)[/yellow]"
    count = f"{state.views}" + (f" / {max_views}" if max_views else "")
    table.add_row("views", literal(count), "")
    table.add_row("board", board, "")  # markup: ours
    table.add_row(
        "source", f"{literal(source)} ({state.frames:d} frames, {state.elapsed_s:.0f} s)", ""
    )
    return table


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
    json_out: JsonOpt = False,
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
    table = Table(title=f"pose of {literal(pat)} (pattern in camera frame)")
    for col in ("image", "found", "x [mm]", "y [mm]", "z [mm]", "rms [px]", "corners"):
        table.add_column(literal(col), justify="right")
    for r in results:
        if not r["found"]:
            table.add_row(literal(r["image"]), "no", "", "", "", "", "")
            continue
        x, y, z = r["t_mm"]
        table.add_row(
            literal(r["image"]),
            "yes",
            f"{x:.2f}",
            f"{y:.2f}",
            f"{z:.2f}",
            f"{r['reprojection_rms_px']:.3f}",
            literal(r["n_corners"]),
        )
    out.print(table)


vision_app = typer.Typer(
    help="The vision sensors on image files (the scene sensor's homography).",
    no_args_is_help=True,
)


@vision_app.command("homography")
def homography_cmd(
    reference: Annotated[Path, typer.Argument(help="Reference image A (the recorded view).")],
    image: Annotated[Path, typer.Argument(help="Image B, matched against A.")],
    features: Annotated[
        str, typer.Option("--features", help="Local features: 'orb' (default) or 'sift'.")
    ] = "orb",
    camera: Annotated[
        Path | None,
        typer.Option(
            "--camera",
            help="camera.toml or an OpenCV calibration file (default: a pinhole at the image "
            "centre with a 60 deg horizontal field of view, no distortion).",
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """The scene sensor's homography from image A to image B (pixels).

    B is matched against A as the sensor matches a frame against its reference view (features,
    ratio test, USAC_MAGSAC); a refusal is one line, "pattern lost: ..." (exit 2)."""
    from cableref.vision._image import load_gray
    from cableref.vision.camera_model import Camera
    from cableref.vision.scene import match_pair, pinhole_camera

    if features not in ("orb", "sift"):
        raise VisionError(f"--features: {features!r} is not 'orb' or 'sift'")
    a, b = load_gray(reference), load_gray(image)
    if a.shape != b.shape:
        raise VisionError(
            f"{image}: image is {b.shape[1]}x{b.shape[0]} px but the reference {reference} is "
            f"{a.shape[1]}x{a.shape[0]} px (one camera takes both)"
        )
    cam = Camera.from_file(camera) if camera is not None else pinhole_camera(a.shape[1], a.shape[0])
    result = match_pair(cam, a, b, features)  # type: ignore[arg-type]
    if json_out:
        print_json(result.to_dict())
        return
    out.print(
        f"{result.n_inliers} of {result.n_matches} matches agree on one plane, "
        f"reprojection {result.reprojection_px:.3f} px; H (pixels, A to B):",
        markup=False,
    )
    for row in result.H:
        out.print("  " + "  ".join(f"{v: .6g}" for v in row), markup=False)
