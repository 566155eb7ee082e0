"""What every command shares: the consoles, the JSON contract, the options every command group
declares alike (``--cell``, ``--json``, ``--fast``, ``--quiet``), the exit codes of a run, number
parsing."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape

from cableref.base.errors import InputError

console = Console(stderr=True)


def literal(value: object) -> str:
    """``value`` as rich prints it, character for character, inside markup: the one way user
    text (a name, a path, a message, a number of unknown kind) reaches rich's markup. rich reads
    ``[...]`` as a tag: ``[/x]`` is a MarkupError, ``[bold]`` a style, ``[mm]`` nothing.
    ``tests/test_cli_markup.py`` checks that every interpolation into markup goes through it."""
    return escape(str(value))


out = Console()

CellOpt = Annotated[Path, typer.Option("--cell", help="Cell config (TOML).")]
#: ``--cell`` where a command has a cell of its own without it (the demos' built-in ones).
CellOrNoneOpt = Annotated[Path | None, typer.Option("--cell", help="Cell config (TOML).")]
#: A built-in cell's name (homing, facade) or a cell file (``study fit-sensor``).
CellNameOpt = Annotated[str, typer.Option("--cell", help="A built-in cell's name or a cell file.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
FastOpt = Annotated[
    bool,
    typer.Option("--fast/--real-time", help="Virtual clock (seconds) or wall clock (simulator)."),
]
QuietOpt = Annotated[bool, typer.Option("--quiet", help="No per-iteration progress.")]

#: The exit code of a referencing run that ended otherwise than converged (or a dry run).
EXIT_NOT_CONVERGED = 3
#: The exit code of a run that the live view's HALT button ended (status ``halted``).
EXIT_HALTED = 4


def exit_code(status: str) -> int:
    """The exit code of a referencing run (``reference``, ``home``, ``demo``) by its status:
    0 converged or a dry run, :data:`EXIT_HALTED` halted from the live view,
    :data:`EXIT_NOT_CONVERGED` every other end (a safety stop, declined)."""
    if status in ("converged", "dry_run"):
        return 0
    if status == "halted":
        return EXIT_HALTED
    return EXIT_NOT_CONVERGED


#: The exit code of a question answered no (``target delete`` without ``--yes``): a run's
#: ``--confirm`` answered no ends with status ``declined`` and :data:`EXIT_NOT_CONVERGED` too.
EXIT_DECLINED = 3


def ask(question: str, *, default: bool = False) -> bool | None:
    """Ask a yes/no ``question`` on stderr (stdout stays the JSON) and read the answer from
    stdin: True or False, or None at the end of input (no terminal: a cron job, ``< /dev/null``),
    which the caller turns into a decline. An answer that is neither yes nor no asks again."""
    suffix = " [Y/n]: " if default else " [y/N]: "
    while True:
        sys.stderr.write(question + suffix)
        sys.stderr.flush()
        try:
            line = sys.stdin.readline()
        except (OSError, ValueError):  # stdin closed
            line = ""
        if line == "":
            sys.stderr.write("\n")
            sys.stderr.flush()
            return None
        value = line.strip().lower()
        if value in ("y", "yes"):
            return True
        if value in ("n", "no"):
            return False
        if value == "":
            return default
        sys.stderr.write("answer y or n\n")


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (the contract of every ``--json`` option)."""
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    sys.stdout.flush()


def checked_number(
    flag: str, value: float, lo: float, hi: float, *, lo_open: bool = False, unit: str = ""
) -> float:
    """A number option, finite and in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), or one
    ``InputError`` naming ``flag``: the one check of the command line's number options (nan,
    inf, a negative duration, a window larger than any image)."""
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise InputError(f"{flag}: must be in {left}{lo:g}, {hi:g}]{unit}, got {value!r}")
    return value


def parse_floats(text: str, n: int, what: str) -> list[float]:
    """Parse ``"1,2,3"`` into exactly ``n`` finite floats, naming ``what`` on error."""
    parts = [p.strip() for p in text.split(",") if p.strip() != ""]
    if len(parts) != n:
        raise InputError(f"{what}: expected {n} comma-separated numbers, got {len(parts)}")
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise InputError(f"{what}: not a number in {text!r}") from exc
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{what}: values must be finite, got {text!r}")
    return values
