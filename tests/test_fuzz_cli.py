"""The hostile sweep's spirit kept as a property (issue 25): any value of the command line's
options, through the command line's own entry point (``cableref.cli.main``, the function the
``cableref`` script calls), ends in exit 0, or exit 2 with exactly one ``error:`` line on
stderr; never a traceback, another exit code or a hang (hypothesis' deadline).

In process rather than in a subprocess so that hundreds of examples cost seconds; the commands
are the ones that answer at once (kinematics, parsing, validation before any capture or motion).
The subprocess tests (``tests/test_cli_contract.py``, ``tests/test_inputs.py``) show the same
contract for the commands that run.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cableref.app.cell import PACKAGE_DATA
from cableref.cli import main

ROBOT = str(PACKAGE_DATA / "robots" / "ipanema3.toml")
CELL = str(PACKAGE_DATA / "cells" / "homing.toml")
SWEEP = settings(
    deadline=timedelta(seconds=10),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,  # the same examples on every run: a failure in CI reproduces locally
)

#: Numbers as a hostile user types them.
NUMBER = st.one_of(
    st.sampled_from(
        [
            "0",
            "-0",
            "-1",
            "1e300",
            "-1e300",
            "1e-320",
            "nan",
            "inf",
            "-inf",
            "",
            "0x10",
            "1_000",
            "abc",
            "5e",
            "--",
            "[red]x",
            " 1 ",
        ]
    ),  # fmt: skip
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**12), 10**12).map(str),
)
#: Strings as a hostile user types them: markup, control characters, paths that are not files.
TEXT = st.one_of(
    st.sampled_from(
        [
            "",
            "[/x] close",
            "[bold]x[/bold]",
            "/dev/null",
            "/",
            ".",
            "-",
            "--help",
            "sim",
            "http://",
            "chessboard:9x6:25",
            "charuco:100x100:5:3:DICT_4X4_50",
            "scene:orb:1e308",
            "chessboard:0x0:-1",
            "\x00",
            "é",
        ]
    ),  # fmt: skip
    st.text(max_size=30),
)


@pytest.fixture
def cli(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[object]:
    """Run ``cableref ARGS`` in process; returns (exit code, stdout, stderr)."""
    monkeypatch.chdir(tmp_path)
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
        capsys.readouterr()
        monkeypatch.setattr(sys, "argv", ["cableref", *args])
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        finally:
            for s, h in saved.items():
                signal.signal(s, h)
        out, err = capsys.readouterr()
        return code, out, err

    yield run


def _contract(code: int, out: str, err: str, args: tuple[str, ...]) -> None:
    assert "Traceback" not in out + err, (args, err[-2000:])
    assert code in (0, 2), (args, code, err[-2000:])
    if code == 2:
        errors = [ln for ln in err.splitlines() if ln.strip()]
        assert len(errors) == 1 and errors[0].startswith("error: "), (args, err[-2000:])


@pytest.mark.slow
@settings(SWEEP, max_examples=50)
@given(pose=st.lists(NUMBER, min_size=0, max_size=7), deg=st.booleans(), mm=st.booleans(),
       as_json=st.booleans())  # fmt: skip
def test_ik_options(cli, capsys, pose: list[str], deg: bool, mm: bool, as_json: bool) -> None:  # type: ignore[no-untyped-def]
    args = ("ik", ROBOT, "--pose", ",".join(pose)) + ("--deg",) * deg + ("--mm",) * mm
    args += ("--json",) * as_json
    _contract(*cli(capsys, *args), args)


@pytest.mark.slow
@settings(SWEEP, max_examples=50)
@given(
    pattern=TEXT,
    outlier=NUMBER,
    window=NUMBER,
    still=NUMBER,
    views=st.one_of(st.none(), NUMBER),
    output=st.sampled_from(["cam.toml", "cam.yaml", "cam.txt", "/nonexistent/c.toml", ".", ""]),
    detector=st.sampled_from(["classic", "sb", "", "x"]),
)
def test_calibrate_options(  # type: ignore[no-untyped-def]
    cli, capsys, pattern, outlier, window, still, views, output, detector
) -> None:
    # No images and no --source: every value is checked and the command refuses in one line.
    args = ("calibrate", "--pattern", pattern, "--outlier-factor", outlier, "--subpix-window",
            window, "--still-px", still, "-o", output, "--detector", detector)  # fmt: skip
    args += () if views is None else ("--views", views)
    code, out, err = cli(capsys, *args)
    _contract(code, out, err, args)
    assert code == 2  # nothing to calibrate from


@pytest.mark.slow
@settings(SWEEP, max_examples=30)
@given(
    command=st.sampled_from([("target", "list"), ("target", "show", "home"), ("plc", "status")]),
    cell=st.one_of(st.just(CELL), TEXT),
    as_json=st.booleans(),
)
def test_cell_commands(cli, capsys, command, cell, as_json) -> None:  # type: ignore[no-untyped-def]
    args = (*command, "--cell", cell) + ("--json",) * as_json
    _contract(*cli(capsys, *args), args)


@pytest.mark.slow
@settings(SWEEP, max_examples=30)
@given(image=TEXT, pattern=TEXT, camera=st.one_of(st.none(), TEXT))
def test_pose_options(cli, capsys, image, pattern, camera) -> None:  # type: ignore[no-untyped-def]
    args = ("pose", image, "--pattern", pattern) + (() if camera is None else ("--camera", camera))
    _contract(*cli(capsys, *args), args)
