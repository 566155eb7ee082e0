"""The referencing procedure on the simulated cell: correction law, safety stops, targets."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from _procedure_common import HOMING, ROOT, drifted, fast_cfg, reference
from _records import events, records
from cableref import _core
from cableref.app.cell import load_cell
from cableref.procedure.correction import CorrectionParams, Step, apply_step, paper_step
from cableref.procedure.records import CommandRecord
from cableref.procedure.run import RunStatus
from cableref.procedure.targets import Target, TargetStore
from cableref.robot.rotation import PoseError, angle_between, elementary, matrix_from_euler


def err(euler_deg: list[float], dc_mm: list[float]) -> PoseError:
    return PoseError(E=np.eye(3), euler_et=np.radians(euler_deg), dc_o=np.array(dc_mm) / 1000)


def test_correction_law_by_hand() -> None:
    p = CorrectionParams()
    # eq. 15: orientation first, the largest axis (b = y), saturated at 3 deg (eq. 12)
    s = paper_step(err([0.5, -4.0, 1.0], [20, 0, 0]), p)
    assert (s.kind, s.axis) == ("rotate", 1) and s.angle_rad == pytest.approx(-math.radians(3))
    s = paper_step(err([0.004, 0.002, -0.02], [20, 0, 0]), p)
    assert (s.kind, s.axis) == ("rotate", 2) and s.angle_rad == pytest.approx(math.radians(-0.02))
    # eq. 14: then -dc_O, each component saturated at 5 mm
    s = paper_step(err([0.005, -0.009, 0.0], [12.0, -2.0, 0.05]), p)
    assert s.kind == "translate"
    np.testing.assert_allclose(s.delta_m, [-0.005, 0.002, -0.00005], atol=1e-15)
    assert paper_step(err([0.009, -0.009, 0.009], [0.099, -0.099, 0]), p).kind == "converged"
    # thresholds are per component: one above is enough
    assert paper_step(err([0.0, 0.0, 0.0], [0.0, 0.101, 0]), p).kind == "translate"
    # accumulation on the commanded pose: R <- R_k(angle) R_cmd, r <- r_cmd + delta
    cmd = np.array([0.1, 0.2, 1.0, 0.01, -0.02, 0.3])
    new = apply_step(cmd, Step("rotate", axis=0, angle_rad=0.002))
    np.testing.assert_allclose(
        matrix_from_euler(new[3:]), elementary(0, 0.002) @ matrix_from_euler(cmd[3:]), atol=1e-15
    )
    np.testing.assert_array_equal(new[:3], cmd[:3])
    new = apply_step(cmd, Step("translate", delta_m=(0.001, -0.002, 0.0)))
    np.testing.assert_allclose(new, cmd + [0.001, -0.002, 0, 0, 0, 0], atol=1e-15)
    with pytest.raises(cr.CablerefError, match="saturation_angle"):
        paper_step(err([1, 0, 0], [0, 0, 0]), CorrectionParams(saturation_angle_deg=0.0))


def test_step_crosses_typed() -> None:
    # the core's Step, with the kind's name for logs and reports; no string is parsed in Rust
    p = CorrectionParams()
    s = paper_step(err([0.0, 0.0, 0.0], [0.0, 0.3, 0.0]), p)
    c = s.core()
    assert c.kind == _core.StepKind.Translate and c.kind.label == "translate"
    assert Step.from_core(c) == s
    assert s.to_dict() == {
        "kind": "translate",
        "axis": 0,
        "angle_deg": 0.0,
        "delta_mm": [0.0, -0.3, 0.0],
        "rotvec_deg": [0.0, 0.0, 0.0],
    }
    assert s.describe() == "translate [-0.000, -0.300, -0.000] mm"  # -dc_O of zeros: -0.0
    twist = Step("twist", delta_m=(0.001, 0.0, 0.0), rotvec_rad=(0.0, 0.0, math.radians(0.5)))
    assert twist.describe() == (
        "twist [+1.000, +0.000, +0.000] mm, 0.5000 deg about [+0.000, +0.000, +1.000]"
    )
    assert Step.from_core(twist.core()) == twist
    # any sequence of three numbers is taken for the vectors
    assert _core.Step(_core.StepKind.Translate, delta_m=np.array([1, 2, 3])).delta_m == (1, 2, 3)
    # values a kind has no use for read as zero
    assert _core.Step(_core.StepKind.Rotate, axis=1, delta_m=(1.0, 0.0, 0.0)).delta_m == (0, 0, 0)
    with pytest.raises(cr.CablerefError, match="kind"):
        apply_step(np.zeros(6), Step("jump"))


@pytest.mark.slow
def test_homing_converges_and_logs_everything(tmp_path: Path) -> None:
    rt, target = drifted(fast_cfg())
    truth = rt.sim.truth.target_pose
    res = reference(rt, target, tmp_path)
    assert res.converged, res.message
    dp = (rt.sim.true_pose - truth)[:3]
    assert np.linalg.norm(dp) < 0.4e-3
    kinds = events(tmp_path)
    assert kinds[0] == "start" and kinds[-1] == "end"
    assert kinds.count("measure") == res.iterations + 1 and kinds.count("command") == res.iterations
    # the orientation steps come first and are one elementary rotation each
    steps = [r.step["kind"] for r in records(tmp_path, CommandRecord)]
    assert "rotate" in steps and steps.index("translate") > steps.index("rotate")
    assert all(s == "translate" for s in steps[steps.index("translate") :])


def test_limits_stop_before_sending(tmp_path: Path) -> None:
    cfg = fast_cfg()
    d = cfg.robot.to_dict()
    # a workspace box that ends 2 mm above the target: the +z correction must be refused
    d["workspace"] = ([-1.0, -1.0, 0.5], [1.0, 1.0, 1.002])
    cfg = cfg.with_overrides(robot=cr.Robot.from_dict(d))
    rt, target = drifted(cfg, d_mm=(0.0, 0.0, -8.0), d_deg=(0.0, 0.0, 0.0))
    res = reference(rt, target, tmp_path)
    assert res.status == RunStatus.Limits and "workspace" in res.message
    # the refused move was never sent: no command and no commanded pose ever left the box
    ends = [r.end[2] for r in records(tmp_path, CommandRecord)]
    assert all(z <= 1.002 for z in ends)
    assert rt.controller.commanded_pose()[2] <= 1.002
    assert rt.sim.controller.moves == len(ends)


@pytest.mark.slow
def test_divergence_returns_to_start(tmp_path: Path) -> None:
    rt, target = drifted(fast_cfg(), d_mm=(0, 0, -8.0), d_deg=(0.0, 0.0, 0.0))
    start = rt.controller.commanded_pose()
    # R_og wrong by 180 deg about x: y and z corrections go the wrong way
    bad = elementary(0, math.pi) @ rt.config.R_og
    res = reference(rt, target, tmp_path, R_og=bad)
    assert res.status == RunStatus.Diverged
    np.testing.assert_allclose(rt.controller.commanded_pose(), start, atol=1e-12)


@pytest.mark.slow
def test_timeout_and_max_iterations(tmp_path: Path) -> None:
    rt, target = drifted(fast_cfg(timeout_s=3.0))
    res = reference(rt, target, tmp_path)
    assert res.status == RunStatus.Timeout and not res.converged
    rt, target = drifted(fast_cfg(max_iterations=1))
    res = reference(rt, target, tmp_path / "b")
    assert res.status == RunStatus.MaxIterations and res.iterations == 1


def test_pattern_lost(tmp_path: Path) -> None:
    rt, target = drifted(fast_cfg())
    rt.sim.camera.occluded = True
    res = reference(rt, target, tmp_path)
    assert res.status == RunStatus.PatternLost and "pattern lost" in res.message
    assert rt.sim.controller.moves == 0  # no correction was sent


@pytest.mark.slow
def test_rog_error_of_five_degrees(tmp_path: Path) -> None:
    cfg = fast_cfg()
    cfg = cfg.with_overrides(sim=dataclasses.replace(cfg.sim, rog_error_deg=(3.0, -3.0, 2.5)))
    rt, target = drifted(cfg)
    res = reference(rt, target, tmp_path)
    assert res.converged, res.message
    assert np.linalg.norm((rt.sim.true_pose - rt.sim.truth.target_pose)[:3]) < 0.4e-3


@pytest.mark.slow
def test_facade_converges(tmp_path: Path) -> None:
    from cableref.app.demo import DemoOptions, run_demo

    s = run_demo(DemoOptions("facade", seed=3, out=tmp_path))
    assert s["converged"], s
    assert np.linalg.norm(s["error_before"]["position_mm"]) > 5.0
    assert np.linalg.norm(s["error_after"]["position_mm"]) < 0.3
    assert max(abs(v) for v in s["error_after"]["orientation_deg"]) < 0.02


@pytest.mark.slow
def test_target_store_is_atomic(tmp_path: Path) -> None:
    store = TargetStore(tmp_path)
    t = Target(
        name="home",
        c_m=[0.0, 0.0, 0.5],
        R_gp=np.eye(3).tolist(),
        commanded_pose=[0.0] * 6,
        mounting="camera_fixed",
        pattern="chessboard:9x6:26.1",
        camera={},
        spread={},
        n_frames=3,
    )
    store.save(t)
    # a writer that is killed at random moments while rewriting the target with big payloads
    code = (
        "import sys, numpy as np\n"
        "from cableref.procedure.targets import Target, TargetStore\n"
        "s = TargetStore(sys.argv[1]); k = 0\n"
        "while True:\n"
        "    k += 1\n"
        "    s.save(Target(name='home', c_m=[k * 1.0, 0.0, 0.5], R_gp=np.eye(3).tolist(),\n"
        "        commanded_pose=[0.0] * 6, mounting='camera_fixed', pattern='p', camera={},\n"
        "        spread={}, n_frames=3, extra={'pad': 'x' * 2_000_000}),\n"
        "        force=True, backup=False)\n"
    )
    for delay in (0.3, 0.45, 0.6, 0.8):
        p = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)])
        time.sleep(delay)
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
        loaded = store.load("home")  # complete, parseable: the old one or a new one
        assert loaded.R_gp == np.eye(3).tolist()
    assert store.names() == ["home"]  # temporary files are not targets


def test_target_store_errors(tmp_path: Path) -> None:
    store = TargetStore(tmp_path)
    with pytest.raises(cr.CablerefError, match="not found"):
        store.load("home")
    with pytest.raises(cr.CablerefError, match="target name"):
        store.path("../evil")
    (tmp_path / "bad.json").write_text('{"name": "bad"}')
    with pytest.raises(cr.ConfigError, match="not a cableref target"):
        store.load("bad")


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (("window_s = 2.5", "window_s = -1"), r"procedure\.window_s: must be > 0"),
        (('kind = "camera_fixed"', 'kind = "camera_above"'), r"mounting\.kind"),
        (('spec = "chessboard:9x6:26.1"', 'spec = "chessbored:9x6:26.1"'), "chessbored"),
        (("settle_s = 2.0", "settle_s = 2.0\nsetle_s = 1"), r"procedure\.setle_s: unknown key"),
        (("R_og_deg = [8.0, -5.0, 0.0]", "R_og_deg = [8.0, -5.0]"), r"mounting\.R_og_deg"),
        (("jpeg_quality = 85", "jpeg_quality = 0"), r"sim\.jpeg_quality"),
        (('controller = "sim"', 'controller = "plc"'), "controller"),
    ],
)
def test_cell_config_errors_name_the_key(tmp_path: Path, edit: tuple[str, str], match: str) -> None:
    text = HOMING.read_text()
    assert edit[0] in text
    p = tmp_path / "cell.toml"
    p.write_text(
        text.replace(edit[0], edit[1], 1).replace('"../robots/', f'"{ROOT}/examples/robots/')
    )
    with pytest.raises(cr.CablerefError, match=match):
        load_cell(p)


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


@pytest.mark.cli
@pytest.mark.slow
def test_demo_cli_json(tmp_path: Path) -> None:
    p = run_cli(
        "demo", "homing", "--seed", "4", "--json", "--out", str(tmp_path / "run"), cwd=tmp_path
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    for k in (
        "scenario",
        "strategy",
        "converged",
        "iterations",
        "sim_time_s",
        "run_dir",
        "error_before",
        "error_after",
    ):
        assert k in out
    assert out["scenario"] == "homing" and out["converged"] is True
    assert np.linalg.norm(out["error_after"]["position_mm"]) < 0.4
    assert max(abs(v) for v in out["error_after"]["orientation_deg"]) < 0.02
    assert (tmp_path / "run" / "log.jsonl").exists()


@pytest.mark.cli
@pytest.mark.slow
def test_target_and_reference_cli(tmp_path: Path) -> None:
    cell = tmp_path / "cell.toml"
    text = HOMING.read_text().replace('"../robots/', f'"{ROOT}/examples/robots/')
    cell.write_text(text.replace("window_s = 2.5", "window_s = 1.0"))
    p = run_cli("target", "record", "home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rec = json.loads(p.stdout)
    assert rec["name"] == "home" and Path(rec["path"]).exists()
    p = run_cli("target", "list", "--cell", str(cell), "--json", cwd=tmp_path)
    assert json.loads(p.stdout)["targets"] == ["home"]
    p = run_cli("target", "show", "home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert json.loads(p.stdout)["c_m"] == rec["c_m"]
    p = run_cli("home", "--cell", str(cell), "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["converged"] is True
    # the run directory of a real procedure gets its report too (no ground truth in it)
    run_dir = Path(d["run_dir"])
    assert Path(d["report"]) == run_dir / "report.html" and (run_dir / "convergence.png").exists()
    assert json.loads((run_dir / "summary.json").read_text())["iterations"] == d["iterations"]
    # R_og given 12 deg off: estimated from probe moves first, then the paper's strategy works
    bad = tmp_path / "bad.toml"
    bad.write_text(
        cell.read_text().replace("rog_error_deg = [0.0, 0.0, 0.0]", "rog_error_deg = [0, 0, 12]")
    )
    p = run_cli("home", "--cell", str(bad), "--estimate-rog", "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["converged"] is True and "learned_rog_error_deg" not in d  # the cell's: paper
    R_est = matrix_from_euler(np.radians(d["rog_estimate"]["euler_deg"]))
    assert math.degrees(angle_between(R_est, load_cell(bad).R_og)) < 0.5
    # without the estimate, the jacobian strategy learns the 12 deg from its responses
    p = run_cli(
        "home",
        "--cell",
        str(bad),
        "--strategy",
        "jacobian",
        "--quick-measure",
        "--json",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["converged"] is True and abs(d["learned_rog_error_deg"] - 12.0) < 3.0
    p = run_cli("home", "--cell", str(cell), "--strategy", "newton", cwd=tmp_path)
    assert p.returncode == 2 and "--strategy" in p.stderr and "Traceback" not in p.stderr
    p = run_cli("reference", "nothere", "--cell", str(cell), cwd=tmp_path)
    assert p.returncode == 2 and "not found" in p.stderr and "Traceback" not in p.stderr
    p = run_cli("target", "delete", "home", "--cell", str(cell), "--yes", cwd=tmp_path)
    assert p.returncode == 0
    p = run_cli("target", "list", "--cell", str(cell), "--json", cwd=tmp_path)
    assert json.loads(p.stdout)["targets"] == []
