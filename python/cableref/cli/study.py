"""``cableref study SPEC.toml --out DIR`` (many simulated runs, their rows in a Parquet dataset),
``cableref study report DIR`` (the heat maps and the aggregates' CSV) and ``cableref study
fit-sensor`` (the surrogate sensor); ``cableref study SPEC`` is ``cableref study run SPEC``."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from cableref.base.errors import InputError
from cableref.cli._common import CellNameOpt, JsonOpt, console, print_json


class _DefaultRun(TyperGroup):
    """A group whose first argument, when it is no subcommand's name, is ``run``'s spec."""

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["run", *args]
        return super().resolve_command(ctx, args)


study_app = typer.Typer(
    cls=_DefaultRun,
    help="Studies over many simulated runs: run a spec, report its map, fit the surrogate sensor.",
    no_args_is_help=True,
)


def _progress_bar() -> tuple[Any, Any]:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    bar = Progress(
        TextColumn("study"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[failed]} failed"),
        TextColumn("{task.fields[rate]:.1f} cases/min"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )
    task = bar.add_task("study", total=None, failed=0, rate=0.0)

    def update(state: Any, row: Any) -> None:
        if row is None:  # the start: what was done before is not this run's rate
            bar.start()
            bar.reset(task, total=state.total, completed=state.done_before, failed=0, rate=0.0)
            return
        bar.update(
            task_id=task,
            completed=state.done_before + state.done,
            failed=state.failed,
            rate=state.rate_per_min,
        )

    return bar, update


@study_app.command("run")
def run_cmd(
    spec: Annotated[Path, typer.Argument(help="The study spec (TOML).", show_default=False)],
    out: Annotated[Path, typer.Option("--out", help="The study's folder (a Parquet dataset).")],
    workers: Annotated[
        int | None,
        typer.Option("--workers", min=1, help="Local worker processes (default: the CPU count)."),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="A Dask scheduler, tcp://HOST:8786: run there."),
    ] = None,
    dask: Annotated[
        bool, typer.Option("--dask", help="Run on a Dask LocalCluster of --workers processes.")
    ] = False,
    sensor: Annotated[
        str | None, typer.Option("--sensor", help="rendered or surrogate (over the spec's).")
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Discard the rows of another spec in --out.")
    ] = False,
    json_out: JsonOpt = False,
) -> None:
    """Run the cases of SPEC that --out does not hold yet, one row per case."""
    from cableref.app.study.runner import connect, run_study
    from cableref.app.study.spec import load_spec

    study = load_spec(spec, sensor=sensor)
    if scheduler is not None and dask:
        raise InputError("--scheduler and --dask: one or the other")
    with contextlib.ExitStack() as stack:
        client = None
        if scheduler is not None:
            client = stack.enter_context(connect(scheduler))
        elif dask:
            from distributed import Client, LocalCluster

            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers or 2,
                    threads_per_worker=1,
                    host="127.0.0.1",
                    dashboard_address=None,
                )
            )
            client = stack.enter_context(Client(cluster))
        bar, update = _progress_bar()
        try:
            state = run_study(
                study, out, workers=workers, client=client, force=force, progress=update
            )
        finally:
            bar.stop()
    summary = {
        "out": str(out),
        "cases": state.total,
        "ran": state.done,
        "failed": state.failed,
        "done_before": state.done_before,
        "digest": study.digest,
    }
    if json_out:
        print_json(summary)
    else:
        typer.echo(
            f"{out}: {state.done} cases run ({state.failed} failed), "
            f"{state.done_before} done before, {state.total} in all",
            err=True,
        )


@study_app.command("report")
def report_cmd(
    dirs: Annotated[
        list[Path],
        typer.Argument(help="Study folders (two: both sensors compared).", show_default=False),
    ],
    x: Annotated[str | None, typer.Option("--x", help="The axis across the maps.")] = None,
    y: Annotated[str | None, typer.Option("--y", help="The axis down the maps.")] = None,
    panel: Annotated[
        str, typer.Option("--panel", help="One panel per value of this axis.")
    ] = "strategy",
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Folder of study.html and aggregates.csv (default DIR/_report)."
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """Write the heat maps of a study (study.html) and its aggregates (aggregates.csv)."""
    from cableref.app.study.store import read_study
    from cableref.reports.study import write_study_report

    rows: list[dict[str, Any]] = []
    for d in dirs:
        rows += read_study(d).to_pylist()
    target = out if out is not None else dirs[0] / "_report"
    files = write_study_report(rows, target, x=x, y=y, panel=panel, title=f"study {dirs[0]}")
    if json_out:
        print_json({"rows": len(rows), **{k: str(v) for k, v in files.items()}})
        return
    for p in files.values():
        typer.echo(str(p))


@study_app.command("fit-sensor")
def fit_sensor_cmd(
    out: Annotated[Path, typer.Option("--out", help="The fitted model (JSON).")],
    cell: CellNameOpt = "homing",
    cameras: Annotated[
        str, typer.Option("--cameras", help="Camera presets, comma-separated.")
    ] = "default,paper",
    poses: Annotated[
        int, typer.Option("--poses", min=3, max=10000, help="Random poses rendered.")
    ] = 30,
    frames: Annotated[int, typer.Option("--frames", min=3, max=1000, help="Frames per pose.")] = 20,
    seed: Annotated[
        int, typer.Option("--seed", min=0, max=2**31 - 1, help="Seed of the poses.")
    ] = 0,
    json_out: JsonOpt = False,
) -> None:
    """Fit the surrogate sensor from the rendered one (--sensor surrogate's model)."""
    from cableref.app.study.surrogate import fit_surrogate
    from cableref.base.files import check_writable

    check_writable(out, "sensor model", suffixes=(".json",))  # before minutes of rendering
    presets = tuple(c.strip() for c in cameras.split(",") if c.strip())
    model = fit_surrogate(cell, cameras=presets, poses=poses, frames=frames, seed=seed)
    model.save(out)
    if json_out:
        print_json(
            {
                "out": str(out),
                "cameras": {
                    k: {
                        "frames": v.frames,
                        "poses": v.poses,
                        "p_lost": v.p_lost,
                        "p_outlier": v.p_outlier,
                    }
                    for k, v in model.cameras.items()
                },
            }
        )
        return
    typer.echo(str(out))
