"""``--dry-run`` and ``--confirm`` through the real command line on the simulated cell: a dry run
plans and checks the first correction, logs it and sends nothing; a "no" when asked ends the run
cleanly with status ``declined``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from _procedure_common import drifted, fast_cfg
from _records import events, records
from cableref.app.workflow import referencing_run
from cableref.procedure.log import Event
from cableref.procedure.records import CommandRecord, EndRecord
from cableref.procedure.run import RunStatus


def _cli(*args: str, cwd: Path, stdin: str = "") -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        input=stdin,
        timeout=180,
        cwd=cwd,
    )


@pytest.mark.cli
@pytest.mark.slow
def test_demo_dry_run_plans_the_first_correction_and_sends_nothing(tmp_path: Path) -> None:
    run = tmp_path / "run"
    p = _cli("demo", "homing", "--dry-run", "--json", "--out", str(run), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["status"] == "dry_run" and out["dry_run"] is True and out["moves_sent"] == 0
    planned = out["planned"]
    assert planned["step"]["kind"] in ("rotate", "translate", "twist")
    assert planned["duration_s"] > 0 and len(planned["end"]) == 6
    assert planned["end"] != planned["start"]
    assert Event.MOVED not in events(run)
    commands = records(run, CommandRecord)
    assert len(commands) == 1 and commands[0].dry_run is True
    assert list(commands[0].end) == planned["end"]
    end = records(run, EndRecord)
    assert len(end) == 1 and end[0].status.label == "dry_run" and end[0].moves_sent == 0


@pytest.mark.cli
def test_dry_run_refuses_the_probe_moves(tmp_path: Path) -> None:
    p = _cli("demo", "homing", "--dry-run", "--estimate-rog", "--json", cwd=tmp_path)
    assert p.returncode != 0
    assert "--dry-run" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.cli
@pytest.mark.slow
def test_confirm_no_ends_the_run_declined(tmp_path: Path) -> None:
    run = tmp_path / "run"
    p = _cli("demo", "homing", "--confirm", "--json", "--out", str(run), cwd=tmp_path, stdin="n\n")
    assert p.returncode == 3, p.stderr
    out = json.loads(p.stdout)  # the question went to stderr
    assert out["status"] == "declined" and out["moves_sent"] == 0
    assert "send " in p.stderr and "?" in p.stderr
    seen = events(run)
    assert Event.COMMAND not in seen and Event.MOVED not in seen


def test_confirm_asks_before_every_move(tmp_path: Path) -> None:
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    asked: list[str] = []

    def yes_twice(step: object, traj: object) -> bool:
        asked.append(step.describe())  # type: ignore[attr-defined]
        return len(asked) <= 2

    with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
        res = run.reference(rt, target, confirm=yes_twice)
    assert res.status == RunStatus.Declined and res.iterations == 2 and len(asked) == 3
    assert asked[2] in res.message
    assert res.halt == "not_needed"


@pytest.mark.cli
@pytest.mark.slow
def test_home_dry_run_through_the_cli(tmp_path: Path) -> None:
    from _procedure_common import HOMING, ROOT

    cell = tmp_path / "cell.toml"
    cell.write_text(
        HOMING.read_text()
        .replace('"../robots/', f'"{ROOT}/examples/robots/')
        .replace("window_s = 2.5", "window_s = 1.0")
    )
    rec = _cli("target", "record", "home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    run = tmp_path / "run"
    p = _cli("home", "--cell", str(cell), "--dry-run", "--json", "--out", str(run), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["status"] == "dry_run" and out["dry_run"] is True and out["moves_sent"] == 0
    assert "planned" in out
    seen = events(run)
    assert Event.MOVED not in seen and seen.count(Event.COMMAND) == 1


@pytest.mark.parametrize("command", [("reference", "home"), ("home",)], ids=["reference", "home"])
@pytest.mark.cli
@pytest.mark.slow
def test_confirm_no_on_reference_and_home_sends_nothing(
    tmp_path: Path, command: tuple[str, ...]
) -> None:
    from _procedure_common import HOMING, ROOT

    cell = tmp_path / "cell.toml"
    cell.write_text(
        HOMING.read_text()
        .replace('"../robots/', f'"{ROOT}/examples/robots/')
        .replace("window_s = 2.5", "window_s = 1.0")
    )
    rec = _cli("target", "record", "home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    run = tmp_path / "run"
    p = _cli(
        *command,
        "--cell",
        str(cell),
        "--confirm",
        "--json",
        "--out",
        str(run),
        cwd=tmp_path,
        stdin="n\n",
    )
    assert p.returncode == 3, p.stderr
    out = json.loads(p.stdout)  # the question went to stderr
    assert out["status"] == "declined" and out["moves_sent"] == 0 and out["iterations"] == 0
    assert out["dry_run"] is False and out["halt"] == "not_needed"
    assert out["final_commanded"] == out["start_pose"]  # the controller was sent nothing
    assert "send " in p.stderr and "?" in p.stderr
    seen = events(run)
    assert Event.COMMAND not in seen and Event.MOVED not in seen
    assert seen.count(Event.MEASURE) == 1
    end = records(run, EndRecord)
    assert len(end) == 1 and end[0].status.label == "declined"
    assert "declined before sending" in end[0].message
