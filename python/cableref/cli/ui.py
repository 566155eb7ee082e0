"""The live view's options (``--ui``, ``--ui-host``, ``--ui-port``) and ``cableref view``."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Annotated

import typer

from cableref.base.errors import InputError
from cableref.cli._common import EXIT_HALTED, CellOpt, FastOpt, checked_number, console

if TYPE_CHECKING:
    from cableref.ui import LiveView

#: The longest ``cableref view --seconds``: a week (without it, the view runs until Ctrl-C).
MAX_VIEW_S = 604_800.0

UiOpt = Annotated[
    bool,
    typer.Option(
        "--ui",
        help="Serve a live view of the run (camera with the target's ghost, convergence plot, "
        "iteration table, HALT button) on http://127.0.0.1 and print its URL. A run ended by "
        f"HALT has status halted and exit code {EXIT_HALTED}.",
    ),
]
UiHostOpt = Annotated[
    str | None,
    typer.Option(
        "--ui-host",
        help="Serve the live view on this address instead of 127.0.0.1 (implies --ui); a random "
        "token is then printed in the URL and every request must carry it (401 without).",
    ),
]
UiPortOpt = Annotated[
    int | None,
    typer.Option("--ui-port", help="Port of the live view (default: a free one, printed)."),
]


def check_ui(enabled: bool, host: str | None, port: int | None) -> None:
    """The live view's options, checked before anything runs: ``--ui-port`` a port and only
    with ``--ui`` (or ``--ui-host``), ``--ui-host`` not empty."""
    if host is not None and not host.strip():
        raise InputError("--ui-host: empty; give an address (e.g. 0.0.0.0) or leave it out")
    if port is not None:
        if not enabled and host is None:
            raise InputError("--ui-port: only with --ui (or --ui-host)")
        if not 0 <= port <= 65535:
            raise InputError(f"--ui-port: must be 0 to 65535, got {port}")


@contextmanager
def live_view(
    enabled: bool, host: str | None, port: int | None, title: str
) -> Iterator[LiveView | None]:
    """A started live view (its URL printed on stderr) for the block, or None without ``--ui``."""
    check_ui(enabled, host, port)
    if not enabled and host is None:
        yield None
        return
    from cableref.ui import DEFAULT_HOST, LiveServer, LiveView

    view = LiveView(title=title)
    server = LiveServer(view, host if host is not None else DEFAULT_HOST, port or 0)
    url = server.start()
    console.print(f"live view: {url}", markup=False, highlight=False)
    if server.token is not None:
        console.print(
            "live view: every request must carry this token (it is in the URL above)",
            markup=False,
            highlight=False,
        )
    try:
        yield view
    finally:
        server.close()


def view_cmd(
    cell: CellOpt,
    target: Annotated[
        str | None,
        typer.Option(help="Stored target whose ghost to show (default: home, when stored)."),
    ] = None,
    fast: FastOpt = False,
    seconds: Annotated[
        float | None,
        typer.Option("--seconds", help="Stop after this many seconds (default: at Ctrl-C)."),
    ] = None,
    ui_host: UiHostOpt = None,
    ui_port: UiPortOpt = None,
) -> None:
    """Look without referencing: the live view of a cell's camera, with the target's ghost and
    the error against it, so the platform can be jogged near the target before a run. The page's
    HALT halts the controller."""
    from cableref.app.cell import load_cell
    from cableref.app.runtime import open_cell
    from cableref.procedure.targets import TargetStore

    check_ui(True, ui_host, ui_port)
    if seconds is not None:
        checked_number("--seconds", seconds, 0.0, MAX_VIEW_S, lo_open=True, unit=" s")
    cfg = load_cell(cell)
    store = TargetStore(cfg.data_dir / "targets")
    name = target if target is not None else ("home" if "home" in store.names() else None)
    tgt = store.load(name) if name is not None else None
    with open_cell(cfg, fast=fast, perturbed=True) as rt:
        title = f"cableref view: {cfg.path.name}" + (f", target {name}" if name else "")
        with live_view(True, ui_host, ui_port, title) as view:
            assert view is not None
            view.watch(rt, tgt)
            end = None if seconds is None else time.monotonic() + seconds
            try:
                while end is None or time.monotonic() < end:
                    time.sleep(0.2)
            except KeyboardInterrupt:
                pass
