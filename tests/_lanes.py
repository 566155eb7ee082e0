"""The test lanes' check (pyproject.toml registers the markers): a test that starts the real
command line in a subprocess must be marked ``cli``, one that serves or reaches the ADS port
48898 ``ads``, one that starts chromedriver ``browser``; else it fails, saying which marker it
lacks and why.

What a test does is watched, not guessed from its source: ``subprocess.Popen`` (the command line
as ``cableref``, ``python -m cableref`` or ``python -c "...cableref.cli..."``; chromedriver) and
``socket.bind`` / ``connect`` on port 48898 in this process (the simulated PLC binds it
here; a probe of the port counts too). A command line in a subprocess
uses ADS when it serves it (``sim serve``, ``demo --network``), asks the PLC (``plc ...``) or
runs a cell file whose controller is ``ads``. AdsLib's own connects (C) are not seen: a test
that only reaches a PLC served elsewhere is seen by that server. The setup of a module- or
session-scoped fixture counts for the test that first requests it.

``slow`` is a time, not a behaviour: the run's summary lists the unmarked tests that took
longer than ``SLOW_S`` (on a loaded machine some will; it does not fail them).
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
from collections.abc import Generator, Sequence
from pathlib import Path
from typing import Any

import pytest

ADS_PORT = 48898
SLOW_S = 2.0
# the commands that serve (sim serve) or ask (plc status / reset) the PLC
_ADS_COMMANDS = ("sim", "plc")
_ADS_CELL = re.compile(r'^\s*controller\s*=\s*"ads"', re.MULTILINE)

_watching: list[dict[str, str]] = []  # kind -> what showed it, for each test running now
_unmarked_slow: list[tuple[str, float]] = []


def _note(kind: str, what: str) -> None:
    if _watching:
        _watching[-1].setdefault(kind, what)


def _argv(args: Any) -> list[str]:
    if isinstance(args, (str, bytes, os.PathLike)):
        return [os.fsdecode(args)] if not isinstance(args, str) else args.split()
    return [os.fsdecode(a) for a in args]


def _cli_args(argv: Sequence[str]) -> list[str] | None:
    """The command line's arguments when ``argv`` runs it, else None."""
    if not argv:
        return None
    if Path(argv[0]).name == "cableref":
        return list(argv[1:])
    for i, a in enumerate(argv[1:-1], start=1):
        nxt = argv[i + 1]
        if a == "-m" and (nxt == "cableref" or nxt.startswith("cableref.cli")):
            return list(argv[i + 2 :])
        if a == "-c" and "cableref.cli" in nxt:
            return list(argv[i + 2 :])
    return None


def _cli_uses_ads(args: Sequence[str]) -> bool:
    if list(args[:2]) == ["plc", "new-project"]:  # writes files, asks no PLC
        return False
    if args and args[0] in _ADS_COMMANDS or "--network" in args:
        # ``sim statics`` computes and exits: the one sim command that neither serves nor asks
        return args[:2] != ["sim", "statics"] or "--network" in args
    for a in args:
        # a regular file only: a test may hand the command a FIFO, which would block a read
        if a.endswith(".toml") and Path(a).is_file():
            try:
                if _ADS_CELL.search(Path(a).read_text(encoding="utf-8")):
                    return True
            except (OSError, UnicodeDecodeError):
                pass
    return False


def _watch_popen(args: Any, executable: Any = None) -> None:
    argv = _argv(args)
    if executable is not None and argv:
        argv = [os.fsdecode(executable), *argv[1:]]
    cli = _cli_args(argv)
    if cli is not None:
        cmd = " ".join(["cableref", *cli[:4]])
        _note("cli", f"starts the command line: {cmd} ...")
        if _cli_uses_ads(cli):
            _note("ads", f"starts a command line that uses ADS: {cmd} ...")
    elif argv and "chromedriver" in Path(argv[0]).name:
        _note("browser", f"starts {argv[0]}")


def _port(address: Any) -> int | None:
    if isinstance(address, tuple) and len(address) >= 2 and isinstance(address[1], int):
        return address[1]
    return None


def install() -> None:
    """Wrap ``subprocess.Popen`` and ``socket.socket``'s bind / connect (once per process)."""
    if getattr(subprocess.Popen, "_lanes_watched", False):
        return
    popen_init = subprocess.Popen.__init__

    def init(self: Any, args: Any, *a: Any, **kw: Any) -> None:
        _watch_popen(args, kw.get("executable"))
        popen_init(self, args, *a, **kw)

    subprocess.Popen.__init__ = init  # type: ignore[method-assign]
    subprocess.Popen._lanes_watched = True  # type: ignore[attr-defined]

    for name in ("bind", "connect", "connect_ex"):
        original = getattr(socket.socket, name)

        def wrapped(self: socket.socket, address: Any, _o: Any = original, _n: str = name) -> Any:
            if _port(address) == ADS_PORT:
                _note("ads", f"socket {_n} on port {ADS_PORT}")
            return _o(self, address)

        setattr(socket.socket, name, wrapped)


def _check(item: pytest.Item, seen: dict[str, str]) -> None:
    missing = [
        f"@pytest.mark.{kind} (it {what})"
        for kind, what in seen.items()
        if item.get_closest_marker(kind) is None
    ]
    if missing:
        pytest.fail(
            f"{item.nodeid} is not marked for its lane: "
            + "; ".join(missing)
            + " (tests/_lanes.py)",
            pytrace=False,
        )


def _watched(item: pytest.Item) -> Generator[None, Any, Any]:
    seen: dict[str, str] = {}
    _watching.append(seen)  # a stack: tests/test_lanes.py runs a test inside a test
    try:
        result = yield
    finally:
        _watching.pop()
    _check(item, seen)
    return result


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Generator[None, Any, Any]:
    return (yield from _watched(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Generator[None, Any, Any]:
    return (yield from _watched(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item) -> Generator[None, Any, Any]:
    return (yield from _watched(item))


def pytest_configure(config: pytest.Config) -> None:
    install()


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when == "call" and report.duration > SLOW_S and "slow" not in report.keywords:
        _unmarked_slow.append((report.nodeid, report.duration))


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _unmarked_slow:
        terminalreporter.section(f"over {SLOW_S:g} s and not marked slow")
        for nodeid, s in sorted(_unmarked_slow, key=lambda x: -x[1]):
            terminalreporter.write_line(f"{s:7.2f} s  {nodeid}")
