"""Reports: convergence.png, summary.json, report.html, eq. (16), ``cableref report``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from _records import records
from cableref.base.errors import CablerefError
from cableref.procedure.log import Event, RunLog
from cableref.procedure.records import EndRecord, SummaryRecord, parse_record
from cableref.reports import (
    PAPER_EQ16,
    TIME_PHASES,
    eq16_rich_table,
    eq16_stats,
    format_eq16,
    load_run,
    write_report,
)


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


PARAMS = {
    "threshold_angle_deg": 0.01,
    "threshold_position_mm": 0.1,
    "saturation_angle_deg": 3.0,
    "saturation_position_mm": 5.0,
}

# (euler_et_deg, dc_o_mm, step) per measurement of the synthetic run
_ITERS: list[tuple[list[float], list[float], dict[str, Any]]] = [
    (
        [-0.4, 0.15, 0.13],
        [-1.05, 0.88, -5.05],
        {"kind": "rotate", "axis": 0, "angle_deg": -0.4, "delta_mm": [0.0, 0.0, 0.0]},
    ),
    (
        [0.005, 0.15, 0.13],
        [-1.05, -1.18, -4.6],
        {"kind": "rotate", "axis": 1, "angle_deg": 0.15, "delta_mm": [0.0, 0.0, 0.0]},
    ),
    (
        [0.004, 0.002, 0.003],
        [-1.04, -1.2, -4.6],
        {"kind": "translate", "axis": 0, "angle_deg": 0.0, "delta_mm": [1.04, 1.2, 4.6]},
    ),
    (
        [0.002, 0.001, -0.001],
        [0.012, -0.034, 0.021],
        {"kind": "converged", "axis": 0, "angle_deg": 0.0, "delta_mm": [0.0, 0.0, 0.0]},
    ),
]

BEFORE = {"position_mm": [-0.129, -1.415, -4.883], "orientation_deg": [0.3924, 0.1486, -0.1312]}
AFTER = {"position_mm": [-0.0107, 0.0099, 0.0234], "orientation_deg": [-0.0011, -0.0023, 0.0009]}


def make_run(run_dir: Path, *, demo: bool = True, end: bool = True) -> Path:
    """A small run log with the events of run.py (and, for a demo, demo.py's)."""
    clock = _Clock()
    with RunLog(run_dir / "log.jsonl", clock=clock, fsync=False) as log:
        if demo:
            log.write(Event.DEMO, scenario="homing", seed=7, cell="homing.toml", fast=True)
            clock.t = 4.5
            log.write(Event.TARGET, name="home", c_m=[-0.1, -0.06, 0.42], true_pose=[0.0] * 6)
            clock.t = 6.5
            log.write(
                Event.PERTURBED,
                drift_mm=[-0.13, -1.41, -4.85],
                drift_deg=[0.39, 0.15, -0.13],
                true_pose=[0.0] * 6,
                error_before=BEFORE,
            )
        t0 = clock.t
        log.write(Event.START, target="home", commanded=[0.0] * 6, strategy="paper", params=PARAMS)
        for i, (e, p, step) in enumerate(_ITERS):
            tc = clock.t
            clock.t += 0.25  # waiting for fresh frames
            ts = clock.t
            clock.t += 2.5
            log.write(
                Event.MEASURE,
                iteration=i,
                euler_et_deg=e,
                dc_o_mm=p,
                c_m=[-0.1, -0.06, 0.42],
                euler_gp_deg=[0.0, 0.0, 0.0],
                std_mm=[0.001, 0.0013, 0.0058],
                std_deg=[0.004, 0.0026, 0.0006],
                n_frames=75 - i,
                t_called=tc,
                t_start=ts,
                t_end=clock.t,
                step=step,
                commanded=[0.0] * 6,
            )
            if step["kind"] == "converged":
                break
            log.write(
                Event.COMMAND,
                iteration=i,
                start=[0.0] * 6,
                end=[0.0] * 6,
                duration_s=0.3 + 0.1 * i,
                step=step,
            )
            t_move = clock.t
            clock.t += 0.3 + 0.1 * i + 0.05  # the move, then the controller reports idle
            t_moved = clock.t
            clock.t += 2.0
            log.write(
                Event.MOVED,
                iteration=i + 1,
                t_move=t_move,
                t_moved=t_moved,
                duration_s=0.3 + 0.1 * i,
                settled_at=clock.t,
            )
        if end:
            log.write(
                Event.END,
                status="converged",
                converged=True,
                iterations=3,
                message="converged after 3 corrections",
                start_pose=[0.0] * 6,
                final_commanded=[0.0] * 6,
                elapsed_s=clock.t - t0,
                final_error={"euler_et_deg": _ITERS[-1][0], "dc_o_mm": _ITERS[-1][1]},
                halt="not_needed",
            )
        if demo and end:
            log.write(
                Event.SUMMARY,
                scenario="homing",
                strategy="paper",
                converged=True,
                status="converged",
                iterations=3,
                sim_time_s=clock.t - t0,
                run_dir=str(run_dir),
                seed=7,
                error_before=BEFORE,
                error_after=AFTER,
                rog_error_deg=[0.0, 0.0, 0.0],
                message="converged after 3 corrections",
            )
    return run_dir


def _check_png(path: Path) -> None:
    img = cv2.imread(str(path))
    assert img is not None, "not a readable image"
    h, w = img.shape[:2]
    assert 500 <= h <= 2000 and 800 <= w <= 3000
    assert img.std() > 10  # not blank


def test_report_of_a_demo_run(tmp_path: Path) -> None:
    run = make_run(tmp_path / "run")
    files = write_report(run)
    assert set(files) == {"convergence_png", "summary_json", "report_html"}
    for p in files.values():
        assert p.is_file() and p.parent == run
    assert not list(run.glob(".*.tmp"))  # atomic writes leave no temp files
    _check_png(files["convergence_png"])

    s = json.loads(files["summary_json"].read_text())
    (end,) = records(run, EndRecord)
    (summary,) = records(run, SummaryRecord)
    assert s["status"] == "converged" and s["converged"] is True and s["iterations"] == 3
    # the summary's copies of the log's records read back as the same records
    assert parse_record(s["end"]) == end and parse_record(s["summary"]) == summary
    assert s["ground_truth"]["error_after"] == AFTER
    rows = s["per_iteration"]
    assert [r["iteration"] for r in rows] == [0, 1, 2, 3]
    for r, (e, p, step) in zip(rows, _ITERS, strict=True):
        assert r["euler_et_deg"] == e and r["dc_o_mm"] == p and r["step"] == step
    assert rows[0]["t_s"] == pytest.approx(2.75)
    assert rows[1]["move"]["duration_s"] == pytest.approx(0.4)
    assert rows[3]["move"] is None
    assert rows[0]["n_frames"] == 75
    # where the time went: by iteration, then the run's totals
    t1 = rows[1]["time_s"]
    assert t1["wait_s"] == pytest.approx(0.25) and t1["window_s"] == pytest.approx(2.5)
    assert t1["compute_s"] == pytest.approx(0.0) and t1["move_s"] == pytest.approx(0.45)
    assert t1["settle_s"] == pytest.approx(2.0)
    assert rows[3]["time_s"]["move_s"] is None and rows[3]["time_s"]["settle_s"] is None
    tot = s["time_s"]
    assert tot["wait_s"] == pytest.approx(1.0) and tot["window_s"] == pytest.approx(10.0)
    assert tot["move_s"] == pytest.approx(0.35 + 0.45 + 0.55)
    assert tot["settle_s"] == pytest.approx(6.0)
    assert tot["other_s"] == pytest.approx(0.0, abs=1e-9)
    assert tot["elapsed_s"] == pytest.approx(sum(tot[k] for k in TIME_PHASES))

    page = files["report_html"].read_text()
    assert page.startswith("<!DOCTYPE html>")
    assert "Where the time went" in page and "measurement window" in page
    assert "title='move: 0.450 s'" in page  # iteration 1's bar
    assert "data:image/png;base64," in page and "<img" in page
    for v in ("-4.883", "+0.3924", "+0.023", "-0.0023"):  # eq. (16) table, before and after
        assert v in page
    assert "+0.445 ± 1.790" in page  # the paper's eq. (16) next to it
    assert "threshold_position_mm" in page and "saturation_angle_deg" in page
    assert "rotate -0.4000 deg about x_O" in page and "translate [+1.040" in page
    assert "-5.050" in page  # dc_O of iteration 0
    assert 'src="http' not in page and "<link" not in page  # self-contained


def test_report_without_ground_truth_or_end(tmp_path: Path) -> None:
    run = make_run(tmp_path / "ref", demo=False, end=False)
    clock = _Clock()
    clock.t = 20.0
    with RunLog(run / "log.jsonl", clock=clock, fsync=False) as log:  # appends
        log.write(Event.DIVERGED, message="diverging: the rotate error grew 3 times in a row")
        log.write(Event.RETURNED, pose=[0.0] * 6)
    files = write_report(run)
    _check_png(files["convergence_png"])
    s = json.loads(files["summary_json"].read_text())
    assert s["ground_truth"] is None and s["summary"] is None and s["demo"] is None
    assert s["status"] == "incomplete" and len(s["per_iteration"]) == 4
    page = files["report_html"].read_text()
    assert "no ground truth" in page and "paper &epsilon;" not in page
    assert "diverging: the rotate error grew 3 times" in page and "returned" in page
    assert [i["event"] for i in s["incidents"]] == ["diverged", "returned"]
    assert load_run(run).t0 == 0.0


def test_report_of_a_run_without_measurements(tmp_path: Path) -> None:
    clock = _Clock()
    with RunLog(tmp_path / "log.jsonl", clock=clock, fsync=False) as log:
        log.write(Event.START, target="home", commanded=[0.0] * 6, strategy="paper", params=PARAMS)
        clock.t = 1.0
        log.write(
            Event.END,
            status="pattern_lost",
            converged=False,
            iterations=0,
            message="lost",
            start_pose=[0.0] * 6,
            final_commanded=[0.0] * 6,
            elapsed_s=1.0,
            final_error={},  # no measurement: no error (as run.py logs it)
            halt="not_needed",
        )
    files = write_report(tmp_path)
    _check_png(files["convergence_png"])
    assert json.loads(files["summary_json"].read_text())["status"] == "pattern_lost"
    assert "No measurements" in files["report_html"].read_text()


def test_bad_run_dirs(tmp_path: Path) -> None:
    with pytest.raises(CablerefError, match="does not exist"):
        write_report(tmp_path / "missing")
    with pytest.raises(CablerefError, match="no log.jsonl"):
        write_report(tmp_path)
    (tmp_path / "log.jsonl").write_text("")
    with pytest.raises(CablerefError, match="empty"):
        write_report(tmp_path)


def _summary(before: list[float], after: list[float], it: int, t: float, ok: bool) -> dict:
    return {
        "scenario": "homing",
        "strategy": "paper",
        "converged": ok,
        "iterations": it,
        "sim_time_s": t,
        "error_before": {"position_mm": before[:3], "orientation_deg": before[3:]},
        "error_after": {"position_mm": after[:3], "orientation_deg": after[3:]},
    }


def test_eq16_numbers_and_layout() -> None:
    sums = [
        _summary([1, 2, 3, 0.1, 0.2, 0.3], [0.01, 0.02, 0.03, 0.001, 0.002, 0.003], 4, 20.0, True),
        _summary(
            [3, 2, -3, 0.3, 0.2, -0.3], [0.03, 0.02, -0.03, 0.003, 0.002, 0.001], 6, 30.0, True
        ),
        _summary([2, 5, 0, 0.2, 0.5, 0.0], [0.02, 0.05, 0.0, 0.002, 0.005, 0.002], 8, 25.0, False),
    ]
    st = eq16_stats(sums)
    b = np.array([[1, 2, 3, 0.1, 0.2, 0.3], [3, 2, -3, 0.3, 0.2, -0.3], [2, 5, 0, 0.2, 0.5, 0]])
    np.testing.assert_allclose(st["error_before"]["mean"], b.mean(axis=0))
    np.testing.assert_allclose(st["error_before"]["std"], b.std(axis=0, ddof=1))
    np.testing.assert_allclose(st["error_before"]["std"][0], 1.0)  # 1, 3, 2: sample std 1
    np.testing.assert_allclose(st["error_after"]["mean"][:3], [0.02, 0.03, 0.0], atol=1e-12)
    assert st["iterations"] == pytest.approx({"mean": 6.0, "std": 2.0})
    assert st["sim_time_s"] == pytest.approx({"mean": 25.0, "std": 5.0})
    assert st["converged"] == 2 and st["n"] == 3 and st["n_ground_truth"] == 3
    assert st["error_after"]["norm_of_mean_position_mm"] == pytest.approx(math.hypot(0.02, 0.03))

    text = format_eq16(sums)
    lines = text.splitlines()
    assert "3 runs" in lines[0] and "homing" in lines[0]
    assert "eps_b" in lines[1] and "eps_a" in lines[1]
    rows = lines[2:8]
    assert [r.split()[0] for r in rows] == ["x", "y", "z", "a", "b", "c"]
    assert "2.000 ± 1.000" in rows[0] and "0.020 ± 0.010" in rows[0]  # x before, after
    assert "0.3000 ± 0.1732" in rows[4] and "0.0030 ± 0.0017" in rows[4]  # b before, after
    assert "⎡" in rows[0] and "⎣" in rows[5]
    assert "6.00 ± 2.00" in text and "25.00 ± 5.00" in text and "2 of 3" in text
    ascii_text = format_eq16(sums, with_paper=True, ascii_only=True)
    assert ascii_text.isascii() and "+-" in ascii_text and "paper eps_b" in ascii_text
    assert f"{PAPER_EQ16['error_after']['mean'][3]:.4f} +- 0.0105" in ascii_text

    one = eq16_stats(sums[:1])
    assert one["error_before"]["std"] == [0.0] * 6 and one["iterations"]["std"] == 0.0
    with pytest.raises(CablerefError):
        eq16_stats([])

    from rich.console import Console

    console = Console(width=200, record=True)
    console.print(eq16_rich_table(sums))
    rendered = console.export_text()
    assert "2.000 ± 1.000" in rendered and "converged 2 of 3" in rendered


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.cli
@pytest.mark.slow
def test_cli_report(tmp_path: Path) -> None:
    run = make_run(tmp_path / "run")
    r = _cli("report", str(run), "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    assert obj["status"] == "converged" and obj["converged"] is True
    for key in ("convergence_png", "summary_json", "report_html"):
        assert Path(obj[key]).is_file()
    from typer.testing import CliRunner

    from cableref.cli import app

    res = CliRunner().invoke(app, ["report", str(run)])  # in-process: the plain output
    assert res.exit_code == 0, res.output
    assert str(run / "report.html") in res.stdout.splitlines()

    r = _cli("report", str(tmp_path / "missing"))
    err = " ".join(r.stderr.split())  # rich wraps long lines
    assert r.returncode == 2
    assert "does not exist" in err and "Traceback" not in err
    empty = tmp_path / "empty"
    empty.mkdir()
    res = CliRunner().invoke(app, ["report", str(empty), "--json"])
    assert isinstance(res.exception, CablerefError) and "no log.jsonl" in str(res.exception)


@pytest.mark.slow
def test_demo_writes_its_report(tmp_path: Path) -> None:
    from cableref.app.demo import DemoOptions, run_demo

    # a small drift: one correction, so that the test stays fast
    s = run_demo(
        DemoOptions(
            "homing", seed=3, out=tmp_path / "demo", drift_mm=[0, 0, 0.5], drift_deg=[0, 0, 0]
        )
    )
    report = Path(s["report"])
    assert report == tmp_path / "demo" / "report.html" and report.is_file()
    _check_png(tmp_path / "demo" / "convergence.png")
    js = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert js["summary"]["iterations"] == s["iterations"]
    assert js["ground_truth"]["error_after"] == s["error_after"]
    assert len(js["per_iteration"]) == s["iterations"] + (1 if s["converged"] else 0)
    # every iteration's time by phase, from the log of a real run
    for row in js["per_iteration"]:
        t = row["time_s"]
        assert t["window_s"] > 0 and t["wait_s"] >= 0
        if row["move"] is not None:
            assert t["move_s"] == pytest.approx(row["move"]["duration_s"], rel=0.05, abs=0.01)
            assert t["settle_s"] >= 0 and t["compute_s"] >= 0
    tot = js["time_s"]
    windows = [r["time_s"]["window_s"] for r in js["per_iteration"]]
    assert tot["window_s"] == pytest.approx(sum(windows))
    assert 0 <= tot["other_s"] < tot["elapsed_s"]
    page = report.read_text()
    assert f"{s['error_after']['position_mm'][2]:+.3f}" in page
