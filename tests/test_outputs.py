"""Every output path is checked before any capture or motion, and what was measured but cannot
be written is kept elsewhere and said so (issue 25, item 6), through the real command."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from test_inputs import _fill, cell_text, one_line_error, run_cli


@pytest.mark.cli
@pytest.mark.parametrize(
    ("output", "needle"),
    [
        ("/nonexistent/x.toml", "folder /nonexistent does not exist"),
        ("cam.txt", "unknown camera file type '.txt'"),
        (".", "a directory, cannot write camera file there"),
    ],
    ids=["no-folder", "suffix", "directory"],
)
def test_calibrate_refuses_its_output_before_the_first_view(
    tmp_path: Path, output: str, needle: str
) -> None:
    r = run_cli("calibrate", "--source", "sim", "--pattern", "chessboard:9x6:25", "-o", output,
                cwd=tmp_path)  # fmt: skip
    one_line_error(r, needle)
    assert "view" not in r.stdout + r.stderr.split("error:")[0]  # nothing was captured


@pytest.fixture
def cell_mount(tmp_path: Path) -> Iterator[Path]:
    """A real 64 KB tmpfs holding the cell file (root can mount one; elsewhere: skipped)."""
    d = tmp_path / "cellfs"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)],
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        (d / "cell.toml").write_text(cell_text(tmp_path), encoding="utf-8")
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


@pytest.mark.cli
def test_latency_refuses_a_read_only_cell_before_any_probe_move(
    tmp_path: Path, cell_mount: Path
) -> None:
    r = subprocess.run(["mount", "-o", "remount,ro", str(cell_mount)], capture_output=True)
    assert r.returncode == 0, r.stderr
    cell = cell_mount / "cell.toml"
    r = run_cli("camera", "latency", "--cell", str(cell), cwd=tmp_path)
    one_line_error(r, str(cell), "cannot write cell file", "Read-only file system")
    assert "probe" not in r.stdout  # refused before the first move


@pytest.mark.cli
@pytest.mark.slow
def test_latency_on_a_full_disk_keeps_the_measurement(tmp_path: Path, cell_mount: Path) -> None:
    cell = cell_mount / "cell.toml"
    before = cell.read_text(encoding="utf-8")
    _fill(cell_mount)  # an empty trial file still fits: the check passes, the write cannot
    r = run_cli("camera", "latency", "--cell", str(cell), "--repeat", "1", cwd=tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    errors = [x for x in r.stderr.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and r.stderr.splitlines()[-1] == errors[0]  # one line, the last
    line = errors[0]
    for needle in ("camera latency", "ms not stored", "No space left", "kept in"):
        assert needle in line, (needle, line)
    kept = Path(line.split("kept in ")[-1].split()[0])
    try:
        got = json.loads(kept.read_text(encoding="utf-8"))
        assert got["cell"] == str(cell) and 0.0 < got["latency_ms"] < 60_000.0
        assert f"camera latency {got['latency_ms']:.1f} ms" in line
    finally:
        kept.unlink()
    assert cell.read_text(encoding="utf-8") == before  # the cell is untouched


@pytest.mark.cli
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("camera", "probe", "sim", "--snapshot", "/nonexistent/a.jpg"), "cannot write snapshot"),
        (("study", "fit-sensor", "--out", "."), "sensor model must end in .json"),
        (("study", "fit-sensor", "--out", "/nonexistent/m.json"), "folder /nonexistent"),
        (("demo", "homing", "--out", "/proc/cableref-run"), "cannot create the run directory"),
    ],
    ids=["probe-snapshot", "fit-sensor-suffix", "fit-sensor-folder", "demo-run-dir"],
)
def test_other_outputs_are_checked_before_the_work(
    tmp_path: Path, args: tuple[str, ...], needle: str
) -> None:
    one_line_error(run_cli(*args, cwd=tmp_path), needle)
