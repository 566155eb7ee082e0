"""The progress lines of a referencing run on the command line (``reference``, ``home``,
``demo``): one per iteration, and the run's end, from the typed run records."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import typer
from rich.console import Console

from cableref.base.errors import CablerefError
from cableref.base.signals import Interrupted
from cableref.cli._common import literal

if TYPE_CHECKING:
    from cableref.procedure.records import EndRecord, MeasureRecord
    from cableref.procedure.run import RunStatus

console = Console(stderr=True)


#: End statuses of a run that an exception ended whose line the command line prints at exit.
# The ends an exception brought (a lost link or device, a stop signal, any other error): said
# once, with the end record, in the line the command line prints for that exception.
def _said_ends() -> tuple[RunStatus, ...]:
    from cableref.procedure.run import RunStatus

    return (RunStatus.LinkLost, RunStatus.Interrupted, RunStatus.Error)


class _Progress:
    """The progress callback: one line per iteration (rich, on stderr), and the run's end.

    A run that a lost link or device or a stop signal ended is said once, when its end record is
    written, in the very line the command line prints for that exception at exit (``error:
    ...``); :func:`_said_once` then exits without printing it again. The report is written after
    the end record (a second or two): the user's last line is the end, not the same error again
    once the report is done. ``quiet``: no iteration lines and no end line, but that one (it is
    the command's error line, which ``--quiet`` keeps)."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet
        self.said_end = False

    def __call__(self, rec: MeasureRecord | EndRecord) -> None:
        _progress_line(rec, self)


def _progress(quiet: bool) -> _Progress:
    """A progress callback printing one line per iteration (none with ``quiet``)."""
    return _Progress(quiet)


@contextmanager
def _said_once(progress: _Progress | None) -> Iterator[None]:
    """A run whose end the progress already said (a lost link, a stop signal) exits with its
    code and no second line."""
    try:
        yield
    except CablerefError:
        if progress is not None and progress.said_end:
            raise typer.Exit(2) from None
        raise
    except Interrupted as exc:
        if progress is not None and progress.said_end:
            raise typer.Exit(exc.exit_code) from None
        raise


def _progress_line(rec: MeasureRecord | EndRecord, state: _Progress) -> None:
    from cableref.procedure.records import EndRecord, MeasureRecord
    from cableref.procedure.run import RunStatus

    said = isinstance(rec, EndRecord) and rec.status in _said_ends()
    if state.quiet and not said:
        return
    if isinstance(rec, MeasureRecord):
        e = ", ".join(f"{v:+.4f}" for v in rec.euler_et_deg)
        p = ", ".join(f"{v:+.3f}" for v in rec.dc_o_mm)
        console.print(
            f"[bold]iter {rec.iteration:2d}[/bold]  E^T [{literal(e)}] deg  "
            f"dc_O [{literal(p)}] mm  ({rec.n_frames:d} frames) -> "
            f"[cyan]{literal(rec.step_text)}[/cyan]",
            highlight=False,
        )
    elif said:
        state.said_end = True
        # The exception's own text, as the command line says it at exit.
        text = literal(rec.error if rec.error is not None else rec.message)
        interrupted = rec.status == RunStatus.Interrupted
        line = f"[yellow]{text}" if interrupted else f"[red]error:[/red] {text}"
        console.print(line, highlight=False, soft_wrap=True)  # markup: ours
    else:
        colour = "green" if rec.converged else "red"
        text = literal(rec.message)  # a message quotes user text: shown as it is
        label = literal(rec.status.label)
        console.print(f"[{colour}]{label}[/{colour}]: {text}", highlight=False)  # markup: ours
        learned = rec.learned_rog_error_deg
        if learned is not None and learned > 1.0:
            # The jacobian strategy copes, but the paper's would not: worth fixing the cell.
            console.print(
                f"[yellow]the responses say the configured R_og is off by {learned:.1f} deg"
                "[/yellow]: re-measure it, or estimate it with --estimate-rog",
                highlight=False,
            )
