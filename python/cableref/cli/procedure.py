"""``cableref target ...``, ``cableref reference``, ``cableref home``, ``cableref demo ...``."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from cableref.base.errors import CablerefError, InputError
from cableref.cli._common import (
    EXIT_DECLINED,
    EXIT_HALTED,
    EXIT_NOT_CONVERGED,
    CellOpt,
    CellOrNoneOpt,
    FastOpt,
    JsonOpt,
    QuietOpt,
    ask,
    exit_code,
    literal,
    parse_floats,
    print_json,
)
from cableref.cli._progress import _progress, _said_once
from cableref.cli.ui import UiHostOpt, UiOpt, UiPortOpt, check_ui, live_view

if TYPE_CHECKING:
    from cableref.app.demo import DemoOptions

if TYPE_CHECKING:
    pass

console = Console(stderr=True)
target_app = typer.Typer(help="Record, list, show and delete stored targets.", no_args_is_help=True)
demo_app = typer.Typer(
    help="The main job on the simulated cell: record, perturb, reference, compare with the truth.",
    no_args_is_help=True,
)


def _store(cfg: Any) -> Any:
    from cableref.procedure.targets import TargetStore

    return TargetStore(cfg.data_dir / "targets")


@target_app.command("record")
def target_record(
    name: Annotated[str, typer.Argument(help="Target name (e.g. home).")],
    cell: CellOpt,
    window_s: Annotated[
        float | None, typer.Option(help="Measurement window (s); default: the cell's.")
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Replace a stored target of this name (the old one is kept as a dated backup, "
            "NAME.json.DATE.bak).",
        ),
    ] = False,
    fast: FastOpt = True,
    json_out: JsonOpt = False,
) -> None:
    """Run a full measurement phase at the current pose and store it as target NAME."""
    from cableref.app.cell import load_cell
    from cableref.app.runtime import open_cell
    from cableref.base.errors import StorageError
    from cableref.procedure.config import ProcedureConfig
    from cableref.procedure.run import record_target
    from cableref.procedure.targets import check_name

    check_name(name)
    if window_s is not None:
        window_s = ProcedureConfig.checked("window_s", window_s, "--window-s")
    cfg = load_cell(cell)
    # Claimed before measuring: an existing target without --force, or a second record of the
    # same name at once, is refused now rather than after a whole window.
    with _store(cfg).recording(name, force=force) as rec:
        with open_cell(cfg, fast=fast) as rt:
            w = cfg.procedure.window_s if window_s is None else window_s
            console.print(f"recording target {literal(repr(name))} ({literal(w)} s window)...")
            t = record_target(name, rt.rig, cell=str(cfg.path), window_s=window_s)
        try:
            path = rec.save(t)
        except StorageError:
            print_json(t.to_dict())  # the measurement itself, whatever happens to the files
            raise
    if json_out:
        print_json(
            {
                "name": name,
                "path": str(path),
                "backup": None if rec.backed_up is None else str(rec.backed_up),
                **t.to_dict(),
            }
        )
    else:
        kept = "" if rec.backed_up is None else f" (the old one kept as {rec.backed_up})"
        console.print(
            f"stored {path}{kept}: c = {[round(v * 1000, 3) for v in t.c_m]} mm, "
            f"{t.n_frames} frames, spread {[round(v, 4) for v in t.spread['std_mm']]} mm",
            markup=False,
            highlight=False,
        )
        scene = t.extra.get("scene")
        if isinstance(scene, dict):  # the plane it measured (a scene target)
            console.print(
                f"plane: normal {[round(float(v), 4) for v in scene['normal']]} "
                f"({float(scene.get('normal_tilt_deg', 0.0)):.2f} deg from the camera's axis, "
                f"{scene.get('normal_source', 'assumed')}), distance "
                f"{float(scene['distance_m']) * 1000:.1f} mm "
                f"({scene.get('scale_source', 'given')})",
                markup=False,
                highlight=False,
            )


@target_app.command("list")
def target_list(cell: CellOpt, json_out: JsonOpt = False) -> None:
    """List the stored targets of a cell (a corrupt one as corrupt, with the reason)."""
    from cableref.app.cell import load_cell

    cfg = load_cell(cell)
    store = _store(cfg)
    scanned = store.scan()
    if json_out:
        print_json(
            {
                "dir": str(store.dir),
                "targets": [n for n, _ in scanned],
                "corrupt": {n: str(t) for n, t in scanned if isinstance(t, Exception)},
            }
        )
        return
    table = Table(title=f"targets in {literal(store.dir)}")
    for col in ("name", "recorded", "frames", "c [mm]"):
        table.add_column(literal(col))
    for n, t in scanned:
        if isinstance(t, Exception):
            table.add_row(literal(n), "[red]corrupt[/red]", "", literal(t))
        else:
            table.add_row(
                literal(n),
                literal(t.recorded_at),
                f"{t.n_frames:d}",
                ", ".join(f"{v * 1000:.2f}" for v in t.c_m),
            )
    Console().print(table)


@target_app.command("show")
def target_show(
    name: Annotated[str, typer.Argument(help="Target name.")],
    cell: CellOpt,
    json_out: JsonOpt = False,
) -> None:
    """Show one stored target."""
    from cableref.app.cell import load_cell

    t = _store(load_cell(cell)).load(name)
    if json_out:
        print_json(t.to_dict())
        return
    from cableref.robot.rotation import euler_from_matrix

    e = [math.degrees(v) for v in euler_from_matrix(t.R)]
    Console().print(
        f"[bold]{literal(t.name)}[/bold] recorded {literal(t.recorded_at)} "
        f"({literal(t.mounting)}, {literal(t.pattern)})\n"
        + literal(
            f"  c*      = [{', '.join(f'{v * 1000:.3f}' for v in t.c_m)}] mm\n"
            f"  R_gp*   = Euler [{', '.join(f'{v:.4f}' for v in e)}] deg\n"
            f"  spread  = {t.spread}\n  frames  = {t.n_frames}\n  command = {t.commanded_pose}"
        )
    )


@target_app.command("delete")
def target_delete(
    name: Annotated[str, typer.Argument(help="Target name.")],
    cell: CellOpt,
    yes: Annotated[bool, typer.Option("--yes", help="Do not ask.")] = False,
) -> None:
    """Delete a stored target."""
    from cableref.app.cell import load_cell

    store = _store(load_cell(cell))
    what = ""
    try:
        store.load(name)  # exists, or a clear error; a corrupt one can be deleted all the same
    except CablerefError as exc:
        if not store.path(name).exists():
            raise
        what = f" (corrupt: {exc})"
    if not yes:
        answer = ask(f"delete target {name!r}{what}?")
        if answer is None:
            raise InputError(
                f"target delete {name!r}: no answer (end of input), not deleted; give --yes to "
                "delete without asking"
            )
        if not answer:
            console.print(f"not deleted: {name}", markup=False, highlight=False)
            raise typer.Exit(EXIT_DECLINED)
    store.delete(name)
    console.print(f"deleted {name}", markup=False, highlight=False)


EstimateRogOpt = Annotated[
    bool,
    typer.Option(
        "--estimate-rog",
        help="Before the procedure, estimate R_og from small probe moves along the axes of H_O "
        "(5 mm each way, the platform returns to its start) and use it instead of the cell's "
        "mounting.R_og_deg: no laser tracker needed.",
    ),
]


StrategyOpt = Annotated[
    str | None,
    typer.Option(help="Correction strategy: paper, geodesic or jacobian (default: the cell's)."),
]
QuickOpt = Annotated[
    bool,
    typer.Option(
        "--quick-measure",
        help="Skip stale frames by their capture stamps instead of the fixed settle (unless "
        "--settle says otherwise), and end each window once the standard error is a quarter of "
        "the thresholds.",
    ),
]


SettleOpt = Annotated[
    str | None,
    typer.Option(
        "--settle",
        help="How a measurement waits after a move: fixed (settle_s), timestamps (by the "
        "camera's capture stamps) or still (no stamps needed: after the camera's latency, once "
        "the pose holds still within the sensor's noise). Default: the cell's settle_mode, or "
        "timestamps with --quick-measure.",
    ),
]


DryRunOpt = Annotated[
    bool,
    typer.Option(
        "--dry-run",
        help="Measure, compute and check the first correction and its trajectory, print and log "
        "them, and send nothing (exit code 0; the JSON says dry_run, moves_sent 0, planned).",
    ),
]
ConfirmOpt = Annotated[
    bool,
    typer.Option(
        "--confirm",
        help="Ask before every move of the procedure, showing the correction; a no ends the run "
        "with status declined (exit code 3).",
    ),
]


def _confirm(enabled: bool) -> Any:
    """The ``--confirm`` question (on stderr: stdout stays the JSON), or None."""
    if not enabled:
        return None

    def confirm(step: Any, traj: Any) -> bool:
        answer = ask(f"send {step.describe()} ({traj.duration:.2f} s move)?")
        if answer is None:  # end of input (no terminal): nothing moves, the run is declined
            console.print(
                "no answer (end of input): the move is declined", markup=False, highlight=False
            )
            return False
        return answer

    return confirm


def _print_planned(planned: dict[str, Any] | None) -> None:
    if planned is None:
        return
    end = ", ".join(f"{v:+.6f}" for v in planned["end"])
    console.print(
        f"dry run, nothing sent: would send {planned['describe']} "
        f"({planned['duration_s']:.2f} s move to [{end}])",
        markup=False,
        highlight=False,
    )


OutOpt = Annotated[
    Path | None, typer.Option("--out", help="Run directory (default under data_dir/runs).")
]


def _exit_for(status: str) -> None:
    """End the command with the exit code of a run that ended with ``status``."""
    code = exit_code(status)
    if code:
        raise typer.Exit(code)


def reference_cmd(
    name: Annotated[str, typer.Argument(help="The stored target to bring the platform back to.")],
    cell: CellOpt,
    fast: FastOpt = True,
    out: OutOpt = None,
    quiet: QuietOpt = False,
    json_out: JsonOpt = False,
    estimate_rog: EstimateRogOpt = False,
    strategy: StrategyOpt = None,
    quick_measure: QuickOpt = False,
    ui: UiOpt = False,
    ui_host: UiHostOpt = None,
    ui_port: UiPortOpt = None,
    dry_run: DryRunOpt = False,
    confirm: ConfirmOpt = False,
    settle: SettleOpt = None,
) -> None:
    """Reference the platform to a stored target (the paper's look-and-move procedure).

    Exit code 0 when converged (or a dry run), 3 when stopped otherwise (declined too), 4 when
    halted from the live view."""
    from cableref.app.cell import load_cell
    from cableref.app.runtime import open_cell
    from cableref.app.workflow import check_dry_run, reference_cell

    check_dry_run(dry_run, estimate_rog)
    check_ui(ui, ui_host, ui_port)

    cfg = load_cell(cell).with_procedure(
        strategy=strategy, quick_measure=quick_measure, settle=settle
    )
    target = _store(cfg).load(name)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%f")
    run_dir = out if out is not None else cfg.data_dir / "runs" / f"{stamp}-{name}"
    talk = not (quiet or json_out)
    if estimate_rog and talk:
        console.print("estimating R_og from probe moves along x, y, z of H_O...")

    def said(est: Any) -> None:
        if talk:
            e = ", ".join(f"{v:.3f}" for v in est.euler_deg)
            console.print(
                f"R_og_deg = [{literal(e)}]  (1 sigma {est.spread_deg:.3f} deg; the cell file "
                f"says {literal(list(cfg.r_og_deg))})",
                highlight=False,
            )

    progress = _progress(quiet or json_out)
    with (
        _said_once(progress),
        live_view(ui, ui_host, ui_port, f"cableref reference {name}") as view,
        open_cell(cfg, fast=fast, perturbed=True) as rt,
    ):
        run = reference_cell(
            rt,
            target,
            run_dir,
            estimate=estimate_rog,
            progress=progress,
            on_estimate=said,
            watcher=view,
            dry_run=dry_run,
            confirm=_confirm(confirm),
        )
    # convergence.png, summary.json, report.html; absent when they could not be written (the
    # log is the record that matters: a converged run still succeeds, with a warning).
    summary = run.summary(target=name)
    if run.report_error is not None:
        console.print(f"warning: {run.report_error}", markup=False, highlight=False)
    if json_out:
        print_json(summary)
    elif not quiet:
        _print_planned(summary.get("planned"))
        console.print(
            f"run directory: {run_dir}  report: {summary['report']}", markup=False, highlight=False
        )
    _exit_for(summary["status"])


def home_cmd(
    cell: CellOpt,
    fast: FastOpt = True,
    out: OutOpt = None,
    quiet: QuietOpt = False,
    json_out: JsonOpt = False,
    estimate_rog: EstimateRogOpt = False,
    strategy: StrategyOpt = None,
    quick_measure: QuickOpt = False,
    ui: UiOpt = False,
    ui_host: UiHostOpt = None,
    ui_port: UiPortOpt = None,
    dry_run: DryRunOpt = False,
    confirm: ConfirmOpt = False,
    settle: SettleOpt = None,
) -> None:
    """Homing: reference to the target named 'home' (exit codes as for reference)."""
    reference_cmd(
        "home",
        cell,
        fast,
        out,
        quiet,
        json_out,
        estimate_rog,
        strategy,
        quick_measure,
        ui,
        ui_host,
        ui_port,
        dry_run,
        confirm,
        settle,
    )


#: Upper bound of ``demo --repeat``: a benchmark of many seeds, not an endless loop.
MAX_REPEAT = 1000


def _floats(text: str | None, what: str) -> tuple[float, float, float] | None:
    if text is None:
        return None
    a, b, c = parse_floats(text, 3, what)
    return (a, b, c)


def _demo(
    options: DemoOptions,
    *,
    repeat: int,
    quiet: bool,
    json_out: bool,
    ui: bool,
    ui_host: str | None,
    ui_port: int | None,
    confirm: bool,
) -> None:
    """Run the demo of ``options`` (a :class:`~cableref.app.demo.DemoOptions`) for ``repeat``
    seeds from ``options.seed``, and print its summary or the seeds' table."""
    from dataclasses import replace

    from cableref.app.demo import run_demo

    if not 1 <= repeat <= MAX_REPEAT:
        raise InputError(f"--repeat: must be in 1..{MAX_REPEAT}, got {repeat}")
    seed0 = options.seed if options.seed is not None else 0
    # The seeds of all runs, seed .. seed + repeat - 1, are the cell's [sim] seed's range.
    if not 0 <= seed0 <= 2**32 - repeat:
        raise InputError(
            f"--seed: must be in 0..{2**32 - repeat} (with --repeat {repeat}), got {seed0}"
        )
    if repeat > 1 and (ui or ui_host is not None):
        raise InputError("--ui: one run at a time (leave out --repeat)")
    check_ui(ui, ui_host, ui_port)
    ask = _confirm(confirm)
    out = options.out
    summaries = []
    for k in range(repeat):
        seed = seed0 + k
        run_out = out if (out is None or repeat == 1) else out / f"seed{seed}"
        progress = _progress(quiet or json_out or repeat > 1)
        title = f"cableref demo {options.scenario}, seed {seed}"
        with _said_once(progress), live_view(ui, ui_host, ui_port, title) as view:
            s = run_demo(
                replace(options, seed=seed, out=run_out),
                progress=progress,
                watcher=view,
                confirm=ask,
            )
        summaries.append(s)
        if repeat > 1 and not json_out:
            console.print(
                f"seed {seed:d}: {literal(s['status'])} in {literal(s['iterations'])} iterations, "
                f"{s['sim_time_s']:.1f} s simulated"
            )
    if repeat == 1:
        s = summaries[0]
        if json_out:
            print_json(s)
        else:
            _print_planned(s.get("planned"))
            _print_eq16([s])
        if s.get("report_error"):
            console.print(f"warning: {s['report_error']}", markup=False, highlight=False)
        _exit_for(s["status"])
        return
    if json_out:
        print_json({"scenario": options.scenario, "runs": summaries})
    else:
        _print_eq16(summaries)


def _print_eq16(summaries: list[dict[str, Any]]) -> None:
    """Error before and after against the ground truth, laid out like the paper's eq. (16)."""
    from cableref.reports import eq16_rich_table

    out = Console()
    out.print(eq16_rich_table(summaries))
    if len(summaries) == 1:
        out.print(
            f"run directory: {summaries[0]['run_dir']}  report: {summaries[0].get('report')}",
            markup=False,
        )


def _demo_command(scenario: str) -> Any:
    def cmd(
        seed: Annotated[
            int, typer.Option(help="Seed of the simulated cell (and of the drift).")
        ] = 0,
        fast: FastOpt = True,
        strategy: StrategyOpt = None,
        drift_mm: Annotated[
            str | None, typer.Option("--drift-mm", help="Perturbation x,y,z (mm).")
        ] = None,
        drift_deg: Annotated[
            str | None, typer.Option("--drift-deg", help="Perturbation a,b,c (deg).")
        ] = None,
        rog_error_deg: Annotated[
            str | None,
            typer.Option("--rog-error-deg", help="Error of the configured R_og a,b,c (deg)."),
        ] = None,
        cell: CellOrNoneOpt = None,
        out: OutOpt = None,
        repeat: Annotated[int, typer.Option(help="Run this many seeds (seed, seed+1, ...).")] = 1,
        quiet: QuietOpt = False,
        json_out: JsonOpt = False,
        network: Annotated[
            bool,
            typer.Option(
                "--network",
                help="Run through the real I/O path: the cell served over ADS (simulated PLC) "
                "and MJPEG on loopback, on the wall clock (like `cableref sim serve --cell`).",
            ),
        ] = False,
        ads_mode: Annotated[
            str | None,
            typer.Option("--ads-mode", help="With --network: ADS mode pose (default) or cables."),
        ] = None,
        estimate_rog: EstimateRogOpt = False,
        quick_measure: QuickOpt = False,
        camera_preset: Annotated[
            str | None,
            typer.Option(
                "--camera-preset",
                help="Simulated camera: default (the cell's) or paper (the paper's wireless "
                "camera: 640 x 480, JPEG, noise, blur, vibration after moves).",
            ),
        ] = None,
        pattern: Annotated[
            str | None,
            typer.Option(
                "--pattern",
                help="Pattern instead of the cell's: 'scene' (a textured plane and the scene "
                "sensor, no printed pattern; 'scene:orb:400' gives the plane's distance in mm) "
                "or a board spec (e.g. 'charuco:10x7:26.1:19:DICT_5X5_100').",
            ),
        ] = None,
        occlusion: Annotated[
            float | None,
            typer.Option(
                "--occlusion",
                help="Hide this fraction of the board (0 to 0.9) the whole run: a grey sheet "
                "on it (a ChArUco board still gives the corners it shows).",
            ),
        ] = None,
        ui: UiOpt = False,
        ui_host: UiHostOpt = None,
        ui_port: UiPortOpt = None,
        dry_run: DryRunOpt = False,
        confirm: ConfirmOpt = False,
        settle: SettleOpt = None,
        no_capture_stamps: Annotated[
            bool,
            typer.Option(
                "--no-capture-stamps",
                help="The simulated camera withholds its capture stamps (as [sim] "
                "capture_stamps = false): frames carry no capture time, as with most USB and IP "
                "cameras.",
            ),
        ] = False,
    ) -> None:
        from cableref.app.demo import DemoOptions

        if ads_mode is not None and not network:
            raise InputError("--ads-mode: only with --network (the demo's ADS path)")
        options = DemoOptions(
            scenario,
            cell_file=cell,
            seed=seed,
            fast=fast,
            strategy=strategy,
            drift_mm=_floats(drift_mm, "--drift-mm"),
            drift_deg=_floats(drift_deg, "--drift-deg"),
            rog_error_deg=_floats(rog_error_deg, "--rog-error-deg"),
            out=out,
            network=network,
            ads_mode="pose" if ads_mode is None else ads_mode,
            estimate_rog=estimate_rog,
            quick_measure=quick_measure,
            camera_preset=camera_preset,
            dry_run=dry_run,
            settle=settle,
            capture_stamps=False if no_capture_stamps else None,
            pattern=pattern,
            occlusion_fraction=occlusion,
        )
        _demo(
            options,
            repeat=repeat,
            quiet=quiet,
            json_out=json_out,
            ui=ui,
            ui_host=ui_host,
            ui_port=ui_port,
            confirm=confirm,
        )

    cmd.__doc__ = {
        "homing": "Homing demo: camera on the ground; the home drifts like the paper's eps_b.",
        "facade": "Facade demo: camera on the platform; arrive ~10 mm and 1 deg off a bracket.",
    }[scenario] + (
        " Without --cell, the scenario's built-in cell. Exit code "
        f"{EXIT_NOT_CONVERGED} when not converged, {EXIT_HALTED} when halted from the live view."
    )
    return cmd


demo_app.command("homing")(_demo_command("homing"))
demo_app.command("facade")(_demo_command("facade"))
