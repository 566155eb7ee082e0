"""Every way a run ends writes its end record once the log exists: a signal before the loop
(during the demo's target recording), a disk that fills during the run, through the real
command."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from cableref.procedure.records import EndRecord, Record, iter_log, read_records
from test_inputs import _fill, one_line_error, run_cli, small_disk, write_cell
from test_stop_path import cli, finish, records, wait_for

pytestmark = [pytest.mark.cli, pytest.mark.slow]
__all__ = ["small_disk"]  # the fixture, used by name


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_demos_recording_writes_the_end_record(
    tmp_path: Path, signum: int, code: int
) -> None:
    run_dir = tmp_path / "run"
    proc = cli(["demo", "homing", "--seed", "1", "--out", str(run_dir)], cwd=tmp_path)
    # the demo has begun (its first record) and not yet recorded its target
    wait_for(lambda: bool(records(run_dir, "demo")), 120.0, "the demo's first record")
    assert not records(run_dir, "target"), "recorded before the signal could be sent"
    proc.send_signal(signum)
    rc, _, err = finish(proc)
    assert rc == code, err
    assert not records(run_dir, "target")  # it ended during the recording
    ends = [r for r in read_records(run_dir / "log.jsonl") if isinstance(r, EndRecord)]
    assert len(ends) == 1, err
    end = ends[0]
    # what it was doing: placing the platform and settling, or recording (as the signal fell)
    assert end.status.label == "interrupted" and end.phase in ("start-up", "recording")
    assert f"{end.phase}: " in end.message
    assert end.halt in ("acknowledged", "not_needed") and end.iterations == 0
    assert (run_dir / "report.html").exists()  # the report of the stopped run, not "incomplete"


def test_a_disk_that_fills_during_a_run_keeps_the_log_and_its_end_record(
    tmp_path: Path, small_disk: Path
) -> None:
    # The run's directory is on a real 64 KB tmpfs, filled once the run has sent its first
    # move: the run stops (exit 2, one line naming where its log went on), halted, and its log,
    # end record included, is whole in the temporary folder.
    run_dir = small_disk / "run"
    proc = cli(["demo", "homing", "--seed", "2", "--out", str(run_dir)], cwd=tmp_path)
    wait_for(lambda: bool(records(run_dir, "command")), 120.0, "the run's first move")
    _fill(small_disk)
    rc, _, err = finish(proc)
    errors = [x for x in err.splitlines() if x.startswith("error:")]
    assert rc == 2 and len(errors) == 1, err[-3000:]
    assert "Traceback" not in err and "No space left" in errors[0]
    moved = Path(errors[0].split("its log goes on in ")[-1].split()[0])
    lines = list(iter_log(moved))
    recs = [r for r in lines if isinstance(r, Record)]
    assert len(recs) == len(lines)  # every line whole: nothing torn, nothing lost
    kinds = [r.event.value for r in recs]
    assert kinds[0] == "demo" and "start" in kinds and "command" in kinds and kinds[-1] == "end"
    end = recs[-1]
    assert isinstance(end, EndRecord) and end.status.label == "error"
    assert "No space left" in (end.error or "")


@pytest.mark.parametrize("source", ["http://junk.invalid/x.mjpg", "http://127.0.0.1:9/", "7"])
def test_a_simulated_cell_refuses_a_camera_it_would_not_use(tmp_path: Path, source: str) -> None:
    # controller = "sim" renders its own camera: a real source would be silently ignored, and
    # `camera latency` / `target record` would measure the simulator instead
    cell = write_cell(tmp_path, ('source = "sim"', f'source = "{source}"'))
    for args in (["target", "record", "home"], ["camera", "latency"]):
        r = run_cli(*args, "--cell", str(cell), cwd=tmp_path)
        one_line_error(r, "camera.source", source, "controller = 'ads'")
