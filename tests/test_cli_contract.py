"""The command line's input and output contract (issue 25, items 7 to 12).

Every case runs the real ``cableref`` in a subprocess (``python -m cableref``), as a person or a
cron job runs it, with a timeout: a command that hangs (a FIFO opened for reading) fails the test
instead of the suite. Bad input is exit code 2 and exactly one line on stderr naming what is
wrong; a prompt asks on stderr, and the end of input declines.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import cableref
from _records import records
from cableref.app.cell import PACKAGE_DATA, default_cell
from cableref.procedure.records import EndRecord

PACKAGE_ROOT = str(Path(cableref.__file__).resolve().parent.parent)
ROBOT = PACKAGE_DATA / "robots" / "ipanema3.toml"
REPO = Path(__file__).resolve().parent.parent
IMAGES = REPO / "examples" / "data" / "opencv-samples" / "chessboard"
CAMERA = REPO / "tests" / "data" / "camera-files" / "opencv_sample_mm.yml"


def run_cli(
    *args: str, cwd: Path, stdin: str | None = "", timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    """``cableref ARGS`` with stdin at end of input unless given (no terminal, as in cron)."""
    # no wrapping (one message, one line); the package this test imported, wherever run from
    path = os.pathsep.join(p for p in (PACKAGE_ROOT, os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, "COLUMNS": "200", "PYTHONPATH": path}
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env,
        input=stdin,
    )


def one_line_error(r: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr[-3000:]
    assert lines[0].startswith("error: "), lines[0]
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def write_cell(tmp_path: Path, edit: tuple[str, str] | None = None) -> Path:
    text = default_cell("homing").read_text(encoding="utf-8")
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{ROBOT.as_posix()}"')
    text = text.replace(
        'data_dir = "cableref-data"', f'data_dir = "{(tmp_path / "data").as_posix()}"'
    )
    if edit is not None:
        assert edit[0] in text, edit[0]
        text = text.replace(edit[0], edit[1], 1)
    p = tmp_path / "cell.toml"
    p.write_text(text, encoding="utf-8")
    return p


def fifo(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(path)
    return path


needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")


# --- item 10 and part of 9: one checked entry for every file read ---------------------------


@needs_fifo
@pytest.mark.cli
def test_fifo_target_is_listed_as_corrupt_and_shown_as_one_line(tmp_path: Path) -> None:
    cell = write_cell(tmp_path)
    fifo(tmp_path / "data" / "targets" / "home.json")
    r = run_cli("target", "list", "--cell", str(cell), "--json", cwd=tmp_path, timeout=60)
    assert r.returncode == 0, r.stderr
    listed = json.loads(r.stdout)
    assert listed["targets"] == ["home"]
    assert "FIFO" in listed["corrupt"]["home"], listed
    one_line_error(
        run_cli("target", "show", "home", "--cell", str(cell), cwd=tmp_path, timeout=60),
        "home.json",
        "FIFO",
        "not a target",
    )


@needs_fifo
@pytest.mark.cli
def test_fifo_inputs_are_refused_by_name(tmp_path: Path) -> None:
    pipe = fifo(tmp_path / "pipe.toml")
    one_line_error(
        run_cli("target", "list", "--cell", str(pipe), cwd=tmp_path, timeout=60),
        "pipe.toml",
        "FIFO",
        "cell file",
    )
    one_line_error(run_cli("ik", str(pipe), cwd=tmp_path, timeout=60), "FIFO", "robot file")
    image = fifo(tmp_path / "view.jpg")
    args = ["pose", str(image), "--camera", str(CAMERA), "--pattern", "chessboard:9x6:25"]
    one_line_error(run_cli(*args, cwd=tmp_path, timeout=60), "view.jpg", "FIFO", "image")
    args = [
        "pose",
        str(IMAGES / "left01.jpg"),
        "--camera",
        str(pipe),
        "--pattern",
        "chessboard:9x6:25",
    ]
    one_line_error(run_cli(*args, cwd=tmp_path, timeout=60), "FIFO", "camera file")
    video = fifo(tmp_path / "stream.mjpeg")  # a video source: OpenCV would wait on it for ever
    r = run_cli("camera", "probe", str(video), "--seconds", "1", cwd=tmp_path, timeout=60)
    one_line_error(r, "stream.mjpeg", "FIFO")


@needs_fifo
@pytest.mark.cli
def test_a_fifo_among_recorded_frames_is_one_line(tmp_path: Path) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    shutil.copy(IMAGES / "left01.jpg", frames / "a.jpg")
    fifo(frames / "b.jpg")
    r = run_cli(
        "camera", "probe", str(frames), "--seconds", "1", "--json", cwd=tmp_path, timeout=60
    )
    assert r.returncode == 0, r.stderr  # a probe reports what went wrong, and ends
    result = json.loads(r.stdout)
    assert result["frames"] == 1 and result["ended"], result
    assert "b.jpg: a FIFO" in result["last_error"], result


@pytest.mark.cli
def test_a_device_is_no_cell(tmp_path: Path) -> None:
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    one_line_error(
        run_cli("target", "list", "--cell", "/dev/zero", cwd=tmp_path, timeout=60),
        "/dev/zero",
        "device",
    )


@pytest.mark.cli
def test_report_of_a_non_utf8_or_deep_log_is_one_line(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "log.jsonl").write_bytes(b'\xff\xfe{"event": "start"}\n')
    one_line_error(run_cli("report", str(run), cwd=tmp_path), "not UTF-8", "line 1")
    (run / "log.jsonl").write_text("[" * 100_000 + "]" * 100_000 + "\n")
    one_line_error(run_cli("report", str(run), cwd=tmp_path), "nested too deep")


def test_a_bad_line_of_a_log_does_not_lose_the_others(tmp_path: Path) -> None:
    from cableref.procedure.records import Record, Unreadable, iter_log, read_log_lines

    good = json.dumps(
        {"event": "demo", "t": 0.0, "scenario": "homing", "seed": 0, "cell": "c", "fast": True}
    )
    log = tmp_path / "log.jsonl"
    log.write_bytes(good.encode() + b"\n\xc3\x28 torn\n" + b"[" * 100_000 + b"\n" + good.encode())
    lines = list(iter_log(log))
    assert [isinstance(x, Record) for x in lines] == [True, False, False, True], lines
    bad = [x for x in lines if isinstance(x, Unreadable)]
    assert [(x.line, x.reason.split(" (")[0]) for x in bad] == [
        (2, "not UTF-8 text"),
        (3, "not JSON"),
    ], bad
    assert len(read_log_lines(log)) == 4


# --- item 8: console markup -----------------------------------------------------------------


@pytest.mark.cli
def test_a_robot_name_with_brackets_is_printed_as_it_is(tmp_path: Path) -> None:
    text = ROBOT.read_text(encoding="utf-8")
    for name in ("[/x] close", "[bold]RB[/bold]"):
        robot = tmp_path / "robot.toml"
        robot.write_text(
            "\n".join(
                f'name = "{name}"' if line.startswith("name =") else line
                for line in text.splitlines()
            ),
            encoding="utf-8",
        )
        r = run_cli("ik", str(robot), "--pose", "0,0,1,0,0,0", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert f"{name}: IK at pose" in r.stdout, r.stdout
        assert "length [m]" in r.stdout  # a header's unit is no style either


@pytest.mark.cli
def test_an_image_path_with_brackets_is_named_as_it_is(tmp_path: Path) -> None:
    image = tmp_path / "[red]view.jpg"
    shutil.copy(IMAGES / "left01.jpg", image)
    r = run_cli(
        "pose", str(image), "--camera", str(CAMERA), "--pattern", "chessboard:9x6:25", cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    assert str(image) in r.stdout, r.stdout


@pytest.mark.cli
def test_camera_probe_names_the_snapshot_it_wrote(tmp_path: Path) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    shutil.copy(IMAGES / "left01.jpg", frames / "a.jpg")
    snap = tmp_path / "[bold]snap.jpg"
    r = run_cli(
        "camera", "probe", str(frames), "--seconds", "0.5", "--snapshot", str(snap), cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    assert snap.is_file()
    assert str(snap) in r.stdout, r.stdout
    assert str(frames) in r.stdout, r.stdout


# --- items 7 and 9: number options, validated once ------------------------------------------

IMAGE = str(IMAGES / "left01.jpg")
OPTION_CASES = [
    (
        ["calibrate", IMAGE, "--pattern", "chessboard:9x6:25", "--outlier-factor", "-1"],
        "--outlier-factor",
    ),
    (
        ["calibrate", IMAGE, "--pattern", "chessboard:9x6:25", "--outlier-factor", "nan"],
        "--outlier-factor",
    ),
    (
        ["calibrate", IMAGE, "--pattern", "chessboard:9x6:25", "--subpix-window", "100000"],
        "--subpix-window",
    ),
    (["calibrate", IMAGE, "--pattern", "chessboard:9x6:25", "--still-px", "inf"], "--still-px"),
    (["view", "--cell", "CELL", "--seconds", "-5"], "--seconds"),
    (["view", "--cell", "CELL", "--seconds", "nan"], "--seconds"),
    (["demo", "homing", "--ads-mode", "foo"], "--ads-mode"),
    # refused before it serves, but a --network demo is an ADS one for the lanes
    pytest.param(
        ["demo", "homing", "--network", "--ads-mode", "foo"], "--ads-mode", marks=pytest.mark.ads
    ),
    (["demo", "homing", "--ui-port", "8080"], "--ui-port"),
    (["demo", "homing", "--ui", "--ui-port", "70000"], "--ui-port"),
    (["demo", "homing", "--ui-host", ""], "--ui-host"),
    (["home", "--cell", "CELL", "--ui-port", "8080"], "--ui-port"),
    (["ik", str(ROBOT), "--deg", "--json", "--pose", "0,0,1,1e300,0,0"], "--pose"),
    (["ik", str(ROBOT), "--json", "--pose", "0,0,1,0,0,7"], "--pose"),
    (["demo", "homing", "--pattern", "scene:orb:1e308"], "plane distance"),
    (["demo", "homing", "--drift-mm", "1e308,0,0"], "--drift-mm"),
    (["demo", "homing", "--rog-error-deg", "0,0,1e300"], "--rog-error-deg"),
    (["demo", "homing", "--pattern", "charuco:100x100:5:3:DICT_4X4_50"], "DICT_4X4_50"),
    (["calibrate", IMAGE, "--pattern", "chessboard:9x6:1e308"], "square size"),
]


@pytest.mark.cli
@pytest.mark.parametrize(
    ("args", "needle"),
    OPTION_CASES,
    ids=[f"{a[0]}{a[-2]}={a[-1]}" for a, _ in (getattr(c, "values", c) for c in OPTION_CASES)],
)
def test_number_options_are_checked(tmp_path: Path, args: list[str], needle: str) -> None:
    cell = str(write_cell(tmp_path))
    args = [cell if a == "CELL" else a for a in args]
    if args[0] == "demo":
        args += ["--out", str(tmp_path / "o")]
    r = run_cli(*args, cwd=tmp_path)
    one_line_error(r, needle)
    assert r.stdout == ""
    assert not (tmp_path / "o").exists()  # refused before anything ran


@pytest.mark.cli
def test_a_cell_with_a_board_beyond_its_dictionary_is_refused(tmp_path: Path) -> None:
    text = default_cell("homing").read_text(encoding="utf-8")
    spec = next(line for line in text.splitlines() if line.startswith("spec ="))
    cell = write_cell(tmp_path, (spec, 'spec = "charuco:100x100:5:3:DICT_4X4_50"'))
    one_line_error(
        run_cli("target", "list", "--cell", str(cell), cwd=tmp_path), "5000 markers", "DICT_4X4_50"
    )


# --- item 11: usage errors are one line too -------------------------------------------------


@pytest.mark.cli
@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["demo", "homing", "--seed", "abc"], ["--seed", "cableref demo homing"]),
        (["target", "list"], ["--cell", "Missing"]),
        (["target", "list", "--bogus"], ["--bogus"]),
        (["bogus"], ["bogus"]),
        (["ik"], ["robot_file"]),
    ],
    ids=["bad-int", "missing-option", "unknown-option", "unknown-command", "missing-argument"],
)
def test_usage_errors_are_one_line(tmp_path: Path, args: list[str], needles: list[str]) -> None:
    r = run_cli(*args, cwd=tmp_path)
    line = one_line_error(r, *needles)
    assert "--help" in line  # where to look next
    assert "╭" not in r.stderr and r.stdout == ""


@pytest.mark.cli
def test_help_is_unchanged(tmp_path: Path) -> None:
    r = run_cli("demo", "homing", "--help", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Usage:" in r.stdout and "--seed" in r.stdout
    r = run_cli(cwd=tmp_path)  # no command: the help, as typer shows it
    assert r.returncode == 2
    assert "Usage:" in r.stdout and "demo" in r.stdout


# --- item 12: prompts -----------------------------------------------------------------------


@pytest.mark.cli
def test_demo_confirm_at_end_of_input_declines(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = run_cli("demo", "homing", "--confirm", "--json", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 3, (r.returncode, r.stderr[-2000:])
    summary = json.loads(r.stdout)  # stdout is the JSON alone: the question went to stderr
    assert summary["status"] == "declined"
    assert "? [y/N]" in r.stderr and "declined" in r.stderr
    assert "Aborted" not in r.stderr and "error" not in r.stderr
    end = records(out, EndRecord)
    assert len(end) == 1 and end[0].status.label == "declined", end


@pytest.mark.cli
def test_target_delete_asks_on_stderr_and_end_of_input_declines(tmp_path: Path) -> None:
    cell = write_cell(tmp_path)
    target = tmp_path / "data" / "targets" / "home.json"
    target.parent.mkdir(parents=True)
    target.write_text("{}")  # corrupt: deletable all the same
    args = ["target", "delete", "home", "--cell", str(cell)]
    r = run_cli(*args, cwd=tmp_path)  # no terminal: stdin at end of input
    assert r.stdout == ""
    assert r.returncode == 2, r.stderr
    err = r.stderr.splitlines()
    assert err[0].startswith("delete target 'home'") and err[0].endswith("[y/N]: "), err
    assert len(err) == 2 and err[1].startswith("error: ") and "--yes" in err[1], err
    assert "Aborted" not in r.stderr and target.exists()
    r = run_cli(*args, cwd=tmp_path, stdin="n\n")
    assert (r.returncode, r.stdout) == (3, ""), r.stderr
    assert target.exists()
    r = run_cli(*args, cwd=tmp_path, stdin="y\n")
    assert (r.returncode, r.stdout) == (0, ""), r.stderr
    assert not target.exists()
