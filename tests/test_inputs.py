"""Every bad input is one line; nothing recorded is lost (issue 18, items 4 and 6).

The command-line cases run the real ``cableref`` in a subprocess (``python -m cableref``) and
assert exit code 2 and exactly one line on stderr that names the key or argument at fault.
"""

from __future__ import annotations

import errno
import http.server
import json
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from _records import records
from cableref.app.cell import PACKAGE_DATA, default_cell, load_cell
from cableref.procedure.records import EndRecord
from cableref.procedure.targets import Target, TargetStore, check_name

ROBOT = PACKAGE_DATA / "robots" / "ipanema3.toml"
SHORT = {"settle_s = 2.0": "settle_s = 0.3", "window_s = 2.5": "window_s = 0.5"}


def cell_text(tmp_path: Path) -> str:
    text = default_cell("homing").read_text(encoding="utf-8")
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{ROBOT.as_posix()}"')
    text = text.replace(
        'data_dir = "cableref-data"', f'data_dir = "{(tmp_path / "data").as_posix()}"'
    )
    for a, b in SHORT.items():
        text = text.replace(a, b)
    return text


def write_cell(tmp_path: Path, edit: tuple[str, str] | None = None, extra: str = "") -> Path:
    text = cell_text(tmp_path)
    if edit is not None:
        assert edit[0] in text, edit[0]
        text = text.replace(edit[0], edit[1], 1)
    p = tmp_path / "cell.toml"
    p.write_text(text + extra, encoding="utf-8")
    return p


def run_cli(*args: str, cwd: Path, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}  # no wrapping: one message, one line
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=env,
        input=stdin,
    )


def one_line_error(r: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr[-3000:]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


CELL_CASES = [
    (("image_size = [1280, 720]", "image_size = 1280"), "camera.image_size"),
    (("seed = 0", "seed = -1"), "sim.seed"),
    (("settle_s = 0.3", "settle_s = 1e308"), "procedure.settle_s"),
    (("window_s = 0.5", "window_s = 1e9"), "procedure.window_s"),
    (("fps = 30.0", "fps = 1e6"), "sim.fps"),
    (("max_iterations = 40", "max_iterations = 100000000"), "procedure.max_iterations"),
    (("linear_velocity_m_s = 0.05", "linear_velocity_m_s = 1e-300"), "limits.linear_velocity"),
    (("fps = 30.0", 'fps = 30.0\n[ads]\nams_port = "abc"'), "ads.ams_port"),
    (("fps = 30.0", 'fps = 30.0\n[ads]\ntimeout_s = "x"'), "ads.timeout_s"),
    (("fps = 30.0", 'fps = 30.0\n[ads]\nams_net_id = "1.2.3"'), "ads.ams_net_id"),
    (("fps = 30.0", "fps = 30.0\n[ads]\nams_prt = 851"), "ads.ams_prt"),
]


@pytest.mark.parametrize(("edit", "key"), CELL_CASES, ids=[k for _, k in CELL_CASES])
def test_cell_errors_name_the_key(tmp_path: Path, edit: tuple[str, str], key: str) -> None:
    with pytest.raises(cr.ConfigError, match=key.replace(".", r"\.")) as info:
        load_cell(write_cell(tmp_path, edit))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("edit", "key"),
    [CELL_CASES[0], CELL_CASES[2], CELL_CASES[4], CELL_CASES[7], CELL_CASES[8]],
    ids=["image_size", "settle_s", "fps", "ams_port", "timeout_s"],
)
@pytest.mark.cli
def test_cli_cell_errors_are_one_line(tmp_path: Path, edit: tuple[str, str], key: str) -> None:
    cell = write_cell(tmp_path, edit)
    one_line_error(run_cli("target", "list", "--cell", str(cell), cwd=tmp_path), key)


@pytest.mark.cli
@pytest.mark.slow
def test_cli_huge_and_deep_toml_are_one_line(tmp_path: Path) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 100_000 + "]" * 100_000)
    one_line_error(run_cli("target", "list", "--cell", str(deep), cwd=tmp_path), "nested too deep")
    big = tmp_path / "big.toml"
    big.write_text("a = [" + "1, " * 1_000_000 + "]")  # 3 MB: refused before parsing
    one_line_error(run_cli("target", "list", "--cell", str(big), cwd=tmp_path), "larger than 1 MB")
    robot = tmp_path / "robot.toml"
    robot.write_text("a = " + "{b=" * 50_000 + "1" + "}" * 50_000)
    one_line_error(run_cli("ik", str(robot), cwd=tmp_path), "invalid TOML at line 1")


@pytest.mark.cli
@pytest.mark.slow
def test_cli_data_dir_on_a_file(tmp_path: Path) -> None:
    (tmp_path / "data").write_text("not a folder")
    cell = write_cell(tmp_path)
    r = run_cli("target", "record", "home", "--cell", str(cell), cwd=tmp_path)
    one_line_error(r, "data_dir", "is a file")


def test_data_dir_below_a_file_or_unwritable(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    cell = write_cell(tmp_path, ('data_dir = "', f'data_dir = "{tmp_path.as_posix()}/f/sub" #'))
    with pytest.raises(cr.ConfigError, match="data_dir: .* cannot be created: .* is a file"):
        load_cell(cell)
    load_cell(write_cell(tmp_path))  # a data_dir still to be created is fine; nothing created
    assert not (tmp_path / "data").exists()


@pytest.mark.cli
def test_cli_ik_refuses_overflowing_poses(tmp_path: Path) -> None:
    r = run_cli("ik", str(ROBOT), "--pose", "1e300,0,1,0,0,0", "--json", cwd=tmp_path)
    one_line_error(r, "cable 0", "out of range")
    assert r.stdout == ""


@pytest.mark.cli
@pytest.mark.slow
def test_cli_robot_files_pulley_radius_and_duplicate_anchors(tmp_path: Path) -> None:
    text = ROBOT.read_text()
    p = tmp_path / "robot.toml"
    p.write_text(text.replace("pulley_radius = 0.10", "", 1))
    one_line_error(run_cli("ik", str(p), cwd=tmp_path), "cables[0].pulley_radius: missing")
    lines = text.splitlines()
    bases = [ln for ln in lines if ln.startswith("base = ")]
    p.write_text(text.replace(bases[2], bases[0], 1))
    one_line_error(run_cli("ik", str(p), cwd=tmp_path), "cables[2].base", "cables[0].base")


@pytest.mark.cli
def test_cli_markup_in_messages_shows_as_typed(tmp_path: Path) -> None:
    cell = write_cell(tmp_path)
    r = run_cli("target", "show", "[x]", "--cell", str(cell), cwd=tmp_path)
    one_line_error(r, "target name '[x]'")
    cell = write_cell(tmp_path, ('spec = "chessboard:9x6:26.1"', 'spec = "[bold]chess[/bold]"'))
    line = one_line_error(run_cli("target", "list", "--cell", str(cell), cwd=tmp_path))
    assert "[bold]chess[/bold]" in line, line  # as typed, not eaten as markup


@pytest.mark.cli
@pytest.mark.ads
@pytest.mark.slow
def test_cli_bounds_on_flags(tmp_path: Path) -> None:
    cell = write_cell(tmp_path)
    r = run_cli("target", "record", "home", "--cell", str(cell), "--window-s", "1e9", cwd=tmp_path)
    one_line_error(r, "--window-s")
    one_line_error(run_cli("demo", "homing", "--repeat", "100000", cwd=tmp_path), "--repeat")
    one_line_error(run_cli("demo", "homing", "--seed", "-1", cwd=tmp_path), "--seed")
    r = run_cli("camera", "probe", "http://127.0.0.1:9/x", "--timeout", "1e9", cwd=tmp_path)
    one_line_error(r, "--timeout")
    r = run_cli("sim", "serve", "--robot", str(ROBOT), "--seconds", "1e12", cwd=tmp_path)
    one_line_error(r, "--seconds")


def _target(name: str = "home", x: float = 0.0) -> Target:
    return Target(
        name=name,
        c_m=[x, 0.0, 0.5],
        R_gp=np.eye(3).tolist(),
        commanded_pose=[0.0] * 6,
        mounting="camera_fixed",
        pattern="chessboard:9x6:26.1",
        camera={},
        spread={"std_mm": [0.0, 0.0, 0.0]},
        n_frames=3,
    )


@pytest.mark.parametrize("name", ["home\n", "home\r", "ho\tme", "home\x00", "", "-x", "a/b", "é"])
def test_strict_target_names(name: str) -> None:
    with pytest.raises(cr.CablerefError, match="target name"):
        check_name(name)


def test_store_replaces_only_with_force_and_keeps_a_backup(tmp_path: Path) -> None:
    store = TargetStore(tmp_path)
    store.save(_target(x=1.0))
    with pytest.raises(cr.CablerefError, match="exists .*--force"):
        store.save(_target(x=2.0))
    assert store.load("home").c_m[0] == 1.0
    store.save(_target(x=2.0), force=True)
    assert store.load("home").c_m[0] == 2.0
    backups = list(tmp_path.glob("home.json.*.bak"))
    assert len(backups) == 1 and json.loads(backups[0].read_text())["c_m"][0] == 1.0
    assert store.names() == ["home"]  # a backup is not a target


def test_store_serialises_records_of_one_name(tmp_path: Path) -> None:
    store = TargetStore(tmp_path)
    with store.recording("home") as rec:
        with pytest.raises(cr.CablerefError, match="being recorded by another process"):
            store.save(_target())
        store.save(_target("other"))  # another name is not held up
        rec.save(_target())
    assert store.names() == ["home", "other"]


@pytest.mark.cli
def test_cli_second_record_of_one_name_is_refused_before_measuring(tmp_path: Path) -> None:
    cell = write_cell(tmp_path)
    store = TargetStore(tmp_path / "data" / "targets")
    with store.recording("home"):
        r = run_cli("target", "record", "home", "--cell", str(cell), cwd=tmp_path)
    one_line_error(r, "'home'", "being recorded")


@pytest.mark.cli
@pytest.mark.slow
def test_cli_record_needs_force_and_keeps_the_old_target(tmp_path: Path) -> None:
    cell = write_cell(tmp_path)
    args = ("target", "record", "home", "--cell", str(cell), "--json")
    first = run_cli(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    r = run_cli(*args, cwd=tmp_path)
    one_line_error(r, "'home' exists", "--force")
    forced = run_cli(*args, "--force", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    out = json.loads(forced.stdout)
    assert out["backup"] and json.loads(Path(out["backup"]).read_text()) == {
        k: v for k, v in json.loads(first.stdout).items() if k not in ("path", "backup")
    }


def test_a_target_that_cannot_be_written_is_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cableref.procedure.targets as targets

    def full(path: object, text: str) -> None:
        if "cableref-target-" not in str(path):
            raise OSError(errno.ENOSPC, "No space left on device")
        (tmp_path / "fallback").mkdir(exist_ok=True)
        Path(tmp_path / "fallback" / Path(str(path)).name).write_text(text)

    monkeypatch.setattr(targets, "atomic_write_text", full)
    with pytest.raises(cr.StorageError, match="not stored: .*No space left.*kept in") as info:
        TargetStore(tmp_path / "t").save(_target())
    assert "\n" not in str(info.value)
    (kept,) = (tmp_path / "fallback").iterdir()
    assert Target.from_dict(json.loads(kept.read_text())).c_m == _target().c_m


@pytest.mark.cli
@pytest.mark.slow
def test_corrupt_targets_are_listed_and_deletable(tmp_path: Path) -> None:
    cell = write_cell(tmp_path)
    tdir = tmp_path / "data" / "targets"
    TargetStore(tdir).save(_target("good"))
    (tdir / "bad.json").write_text("{ not json")
    r = run_cli("target", "list", "--cell", str(cell), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["targets"] == ["bad", "good"] and list(out["corrupt"]) == ["bad"]
    r = run_cli("target", "list", "--cell", str(cell), cwd=tmp_path)
    assert r.returncode == 0 and "corrupt" in r.stdout, r.stderr
    r = run_cli("target", "delete", "bad", "--cell", str(cell), "--yes", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert TargetStore(tdir).names() == ["good"]


def test_a_report_that_cannot_be_written_is_a_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cableref.app.workflow as workflow
    from cableref.base.clock import VirtualClock
    from cableref.procedure.log import Event

    def full(run_dir: Path) -> dict[str, Path]:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(workflow, "write_report", full)
    with workflow.referencing_run(tmp_path / "run", VirtualClock()) as run:
        run.log.write(Event.DEMO, scenario="x", seed=0, cell="c", fast=True)
    assert run.report == {} and run.report_error is not None
    assert "No space left" in run.report_error
    assert (tmp_path / "run" / "log.jsonl").read_text()  # the log is kept


@pytest.fixture
def html_server() -> Iterator[str]:
    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (the http.server API)
            body = b"<html><body>a router's login page</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}/"
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.mark.cli
def test_cli_probe_of_a_web_page_says_what_it_got(tmp_path: Path, html_server: str) -> None:
    r = run_cli("camera", "probe", html_server, "--seconds", "1", "--timeout", "3", cwd=tmp_path)
    one_line_error(r, "got text/html, not an MJPEG stream")


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A real 64 KB tmpfs as the cell's data_dir (root can mount one; elsewhere: skipped)."""
    d = tmp_path / "data"
    d.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)], capture_output=True, text=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def _fill(d: Path) -> Path:
    """Fill the file system of ``d`` to the last byte; returns the filler."""
    filler = d / "filler"
    with filler.open("wb", buffering=0) as f:  # unbuffered: nothing left to flush at close
        try:
            while True:
                f.write(b"\0" * 1024)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    return filler


@pytest.mark.cli
@pytest.mark.slow
def test_a_full_disk_through_the_cli_loses_no_target_and_no_run(
    tmp_path: Path, small_disk: Path
) -> None:
    cell = write_cell(tmp_path)
    first = run_cli("target", "record", "home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    stored = small_disk / "targets" / "home.json"
    before = stored.read_text()
    filler = _fill(small_disk)
    # the disk is full: a new record of the target is kept elsewhere, the old one is intact
    r = run_cli("target", "record", "home", "--force", "--cell", str(cell), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    errors = [x for x in r.stderr.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and r.stderr.splitlines()[-1] == errors[0]  # one line, the last
    for needle in ("'home' not stored", "No space left", "kept in"):
        assert needle in errors[0]
    kept = Path(errors[0].split("kept in ")[-1].split()[0])
    assert kept.is_file() and Target.from_dict(json.loads(kept.read_text())).name == "home"
    kept.unlink()
    assert stored.read_text() == before
    # room for the log, not for the report's plot: the run converges, exits 0 with a warning
    filler.unlink()
    (small_disk / "ballast").write_bytes(b"\0" * 40_000)
    r = run_cli("home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout)
    assert out["converged"] is True
    assert "report" in r.stderr.lower() and "No space left" in r.stderr
    ends = records(Path(out["run_dir"]), EndRecord)
    assert len(ends) == 1 and ends[0].status.label == "converged"
