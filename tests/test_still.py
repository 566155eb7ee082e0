"""Fresh frames from a camera without capture stamps, through the real command line on the
simulated cell: settle mode ``still`` (after the camera's latency, once the pose holds still
within the sensor's noise), the stamped mode refusing a camera without stamps, ``cableref camera
latency`` measuring the simulated camera's delay and writing it into the cell file, and a
platform that never holds still ending with a clear status."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import httpx
import pytest

from _records import events, records
from cableref.app.cell import load_cell, write_camera_latency
from cableref.base.errors import ConfigError
from cableref.procedure.log import Event
from cableref.procedure.records import EndRecord, MeasureRecord, MovedRecord

ROOT = Path(__file__).resolve().parents[1]
HOMING = ROOT / "examples" / "cells" / "homing.toml"


def _cli(*args: str, cwd: Path, stdin: str = "") -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        input=stdin,
        timeout=300,
        cwd=cwd,
    )


def _cell(tmp: Path, *, sim: str = "", procedure: str = "", camera: str = "") -> Path:
    """The built-in homing cell with its robot path made absolute and lines added to its
    tables (a window of 1 s, to keep the runs short)."""
    text = (
        HOMING.read_text()
        .replace('"../robots/', f'"{ROOT}/examples/robots/')
        .replace("window_s = 2.5", "window_s = 1.0")
        .replace("[sim]\n", "[sim]\n" + sim)
        .replace("[procedure]\n", "[procedure]\n" + procedure)
        .replace("[camera]\n", "[camera]\n" + camera)
    )
    p = tmp / "cell.toml"
    p.write_text(text)
    return p


def _moves_and_measures(run: Path) -> tuple[list[MovedRecord], list[MeasureRecord]]:
    return records(run, MovedRecord), records(run, MeasureRecord)


@pytest.mark.cli
@pytest.mark.slow
def test_demo_still_settle_converges_without_capture_stamps(tmp_path: Path) -> None:
    run = tmp_path / "run"
    p = _cli(
        "demo",
        "homing",
        "--quick-measure",
        "--settle",
        "still",
        "--no-capture-stamps",
        "--json",
        "--out",
        str(run),
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["status"] == "converged", out["message"]
    assert out["settle_mode"] == "still" and out["capture_stamps"] is False
    pos = sum(v * v for v in out["error_after"]["position_mm"]) ** 0.5
    assert pos < 0.2 and max(abs(v) for v in out["error_after"]["orientation_deg"]) < 0.02
    moved, measures = _moves_and_measures(run)
    assert moved and len(measures) == len(moved) + 1
    for mv, m in zip(moved, measures[1:], strict=True):
        # Only frames arriving the latency (the cell has none: settle_s, 2 s) after the move's
        # end count, and those the window starts with are still.
        assert mv.settled_at == pytest.approx(mv.t_move + mv.duration_s + 2.0, abs=1e-6)
        assert m.t_start >= mv.settled_at - 1e-9
        assert m.settle is not None and m.settle["mode"] == "still"


@pytest.mark.cli
@pytest.mark.slow
def test_home_still_settle_from_the_cell_file(tmp_path: Path) -> None:
    cell = _cell(
        tmp_path,
        sim="capture_stamps = false\n",
        procedure='settle_mode = "still"\nearly_stop_fraction = 0.25\n',
        camera="latency_ms = 1520.0\n",
    )
    cfg = load_cell(cell)
    assert cfg.sim.capture_stamps is False and cfg.camera_latency_s == pytest.approx(1.52)
    rec = _cli("target", "record", "home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    run = tmp_path / "run"
    p = _cli("home", "--cell", str(cell), "--json", "--quiet", "--out", str(run), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["status"] == "converged", out["message"]
    moved, measures = _moves_and_measures(run)
    for mv, m in zip(moved, measures[1:], strict=True):
        assert mv.settled_at == pytest.approx(mv.t_move + mv.duration_s + 1.52, abs=1e-6)
        assert m.t_start >= mv.settled_at - 1e-9


@pytest.mark.cli
@pytest.mark.slow
def test_stamped_settle_refuses_a_camera_without_stamps(tmp_path: Path) -> None:
    run = tmp_path / "run"
    p = _cli(
        "demo",
        "homing",
        "--quick-measure",
        "--no-capture-stamps",
        "--json",
        "--out",
        str(run),
        cwd=tmp_path,
    )
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert "settle_mode" in err and "capture stamps" in err and "--settle still" in err
    seen = events(run)
    assert Event.COMMAND not in seen and Event.MOVED not in seen  # refused before a move
    assert Event.MEASURE not in seen
    end = records(run, EndRecord)
    assert len(end) == 1 and end[0].status.label == "error" and "capture stamps" in end[0].message
    bad = _cli("demo", "homing", "--settle", "sometimes", cwd=tmp_path)
    assert bad.returncode == 2 and "--settle" in bad.stderr and "still" in bad.stderr
    # without --json the progress says the end: the same one line, not twice
    p = _cli("demo", "homing", "--quick-measure", "--no-capture-stamps", cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = [x for x in p.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: procedure.settle_mode"), p.stderr


@pytest.mark.cli
@pytest.mark.slow
def test_camera_latency_measures_the_simulated_delay_and_writes_it(tmp_path: Path) -> None:
    cell = _cell(tmp_path, sim="# the simulated wireless delay\n", camera="")
    text = cell.read_text().replace("delay_s = 1.5", "delay_s = 0.8")
    cell.write_text(text)
    p = _cli("camera", "latency", "--cell", str(cell), "--repeat", "2", "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert len(out["samples_ms"]) == 4 and out["probe_mm"] == 2.0
    # The simulated camera shows the scene 0.8 s late; its pose history is kept every 50 ms, so
    # what a frame shows is up to 50 ms older still.
    assert 790.0 <= out["latency_ms"] <= 860.0, out
    assert out["spread_ms"] < 20.0
    w = out["written"]
    assert w["key"] == "camera.latency_ms" and Path(w["file"]) == cell.resolve()
    new = cell.read_text()
    assert w["line"] in new
    # The rest of the file is as it was: one line added under [camera].
    old_lines, new_lines = text.splitlines(), new.splitlines()
    added = [ln for ln in new_lines if ln not in old_lines]
    assert added == [w["line"]] and [ln for ln in new_lines if ln != w["line"]] == old_lines
    assert load_cell(cell).camera_latency_ms == pytest.approx(round(out["latency_ms"], 1))
    # The platform is back where it started: a second run measures from there again.
    assert max(out["shown_mm"]) < 2.1


def test_write_camera_latency_replaces_its_line_and_keeps_the_rest(tmp_path: Path) -> None:
    cell = _cell(tmp_path, camera="latency_ms = 100.0  # old\n")
    before = cell.read_text()
    cell.chmod(0o640)
    line = write_camera_latency(cell, 1234.56, "measured")
    assert line == "latency_ms = 1234.6  # measured"
    after = cell.read_text()
    assert after == before.replace("latency_ms = 100.0  # old", line)
    assert cell.stat().st_mode & 0o777 == 0o640
    assert tomllib.loads(after)["camera"]["latency_ms"] == 1234.6
    # A multi-line array in [camera] is no table header.
    multi = tmp_path / "multi.toml"
    multi.write_text(
        before.replace(
            "camera_matrix = [[1100.0, 0.0, 640.0], [0.0, 1100.0, 360.0], [0.0, 0.0, 1.0]]",
            "camera_matrix = [\n  [1100.0, 0.0, 640.0],\n  [0.0, 1100.0, 360.0],\n"
            "  [0.0, 0.0, 1.0],\n]",
        ).replace("latency_ms = 100.0  # old\n", "")
    )
    write_camera_latency(multi, 55.0)
    assert load_cell(multi).camera_latency_ms == 55.0
    assert load_cell(multi).camera.fx == 1100.0
    inline = tmp_path / "inline.toml"
    inline.write_text(before.replace("[camera]\n", "camera.source = 'sim'\n[camera_x]\n", 1))
    with pytest.raises(ConfigError, match=r"\[camera\] table header"):
        write_camera_latency(inline, 10.0)
    bad = _cell(tmp_path, camera="latency_ms = -5\n")
    with pytest.raises(ConfigError, match="camera.latency_ms"):
        load_cell(bad)


@pytest.mark.cli
@pytest.mark.slow
def test_never_still_ends_with_a_clear_status_within_the_timeout(tmp_path: Path) -> None:
    # A platform that rings for a minute after every change of its pose (an elastic cell): after
    # the first correction the pose never holds still within the camera's noise.
    cell = _cell(
        tmp_path,
        sim="capture_stamps = false\nvibration_mm = 1.0\nvibration_decay_s = 60.0\n",
        procedure='settle_mode = "still"\nstill_timeout_s = 3.0\n',
        camera="latency_ms = 1500.0\n",
    )
    rec = _cli("target", "record", "home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    run = tmp_path / "run"
    p = _cli("home", "--cell", str(cell), "--json", "--quiet", "--out", str(run), cwd=tmp_path)
    assert p.returncode == 3, p.stderr
    out = json.loads(p.stdout)
    assert out["status"] == "not_still", out["message"]
    assert "still_timeout_s = 3" in out["message"] and "did not hold still" in out["message"]
    moved, measures = _moves_and_measures(run)
    assert len(moved) == 1 and len(measures) == 1
    # Ended within the timeout: the move's end, the latency, then at most still_timeout_s and
    # a frame.
    (ended,) = records(run, EndRecord)
    assert ended.t is not None and ended.t <= moved[0].settled_at + 3.0 + 0.1
    assert ended.halt == "not_needed"


@pytest.mark.parametrize("stamps", [True, False], ids=["stamped", "withheld"])
def test_mjpeg_server_withholds_the_stamps(stamps: bool) -> None:
    # The simulated cell served over the network (`sim serve --cell`, `demo --network`) withholds
    # them too with [sim] capture_stamps = false: its MJPEG parts carry no X-Timestamp.
    from _camera_fakes import seq_image
    from cableref.camera import MjpegServer, MjpegSource

    with MjpegServer(seq_image, fps=30.0, stamps=stamps) as srv, MjpegSource(srv.url) as cam:
        frame = cam.latest(timeout=5.0)
        snap = httpx.get(srv.snapshot_url, timeout=5.0)
    assert (frame.captured is not None) is stamps
    assert ("x-timestamp" in snap.headers) is stamps


@pytest.mark.cli
@pytest.mark.slow
def test_camera_latency_refuses_a_probe_too_small_to_time(tmp_path: Path) -> None:
    cell = _cell(tmp_path)
    before = cell.read_text()
    p = _cli(
        "camera", "latency", "--cell", str(cell), "--probe-mm", "0.001", "--repeat", "1",
        cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip().splitlines()[-1]
    assert "too small to time" in err and "--probe-mm" in err and "Traceback" not in p.stderr
    assert cell.read_text() == before  # nothing written
    far = _cli("camera", "latency", "--cell", str(cell), "--probe-mm", "0", cwd=tmp_path)
    assert far.returncode == 2 and "--probe-mm: must be > 0" in far.stderr
