"""Every way a run ends writes its end record once the log exists: a signal before the loop
(during the demo's target recording) too, through the real command."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from cableref.procedure.records import EndRecord, read_records
from test_stop_path import cli, finish, records, wait_for

pytestmark = [pytest.mark.cli, pytest.mark.slow]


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
