"""Beyond the paper on the simulated cell: the geodesic and jacobian strategies, a wrong R_og,
the paper's camera, shorter measurement phases."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from _procedure_common import HOMING, drifted, fast_cfg, reference
from _records import records
from cableref import _core
from cableref.app.demo import DemoOptions, run_demo
from cableref.procedure.config import ProcedureConfig
from cableref.procedure.correction import CorrectionParams, Strategy, measurement_noise
from cableref.procedure.records import CommandRecord, MeasureRecord, MovedRecord
from cableref.procedure.run import RunStatus
from cableref.robot.rotation import PoseError, exp
from cableref.vision.filters import PoseEstimate


def largest_angle(entry: dict[str, list[float]]) -> float:
    return max(abs(v) for v in entry["orientation_deg"])


@pytest.mark.parametrize("axis", [0, 2])
@pytest.mark.slow
def test_jacobian_with_rog_sixty_degrees_off(tmp_path: Path, axis: int) -> None:
    # The paper's strategy stalls in a limit cycle from about 60 deg; the jacobian strategy learns
    # the error of R_og from its first responses and converges in a few iterations.
    rog = [0.0, 0.0, 0.0]
    rog[axis] = 60.0
    s = run_demo(
        DemoOptions(
            "homing",
            seed=3,
            strategy="jacobian",
            rog_error_deg=rog,
            quick_measure=True,
            out=tmp_path,
        )
    )
    assert s["converged"], s["message"]
    assert s["iterations"] <= 8
    assert np.linalg.norm(s["error_before"]["position_mm"]) > 5.0
    assert np.linalg.norm(s["error_after"]["position_mm"]) < 0.2
    assert largest_angle(s["error_after"]) < 0.015
    # What it learnt: the given R_og is 60 deg off, to a few degrees (the moves are mostly along
    # z, which say little of a rotation about z; a few degrees cost nothing in convergence).
    assert s["learned_rog_error_deg"] == pytest.approx(60.0, abs=5.0)
    # every correction was one simultaneous 6-DOF twist
    kinds = {r.step["kind"] for r in records(tmp_path, CommandRecord)}
    assert kinds == {"twist"}


@pytest.mark.slow
def test_paper_strategy_fails_with_rog_sixty_degrees_off(tmp_path: Path) -> None:
    # The same drift and R_og error as above, on a budget of 15 corrections: the paper's
    # strategy, one elementary rotation at a time through a wrong R_og, does not get there.
    cfg = fast_cfg(max_iterations=15)
    cfg = cfg.with_overrides(
        sim=dataclasses.replace(cfg.sim, seed=3, rog_error_deg=(60.0, 0.0, 0.0)),
    )
    rt, target = drifted(cfg, d_mm=None)
    res = reference(rt, target, tmp_path)
    assert not res.converged, res.message
    assert res.status in (RunStatus.Stalled, RunStatus.MaxIterations), res.message
    assert res.learned_rog_error_deg is None  # only the jacobian strategy learns


@pytest.mark.slow
def test_jacobian_with_the_paper_camera(tmp_path: Path) -> None:
    # Seed 3 with the paper's noisy wireless camera (and vibration): a rank-one update from the
    # small, noisy last moves used to corrupt the sensitivity and make this run diverge.
    s = run_demo(
        DemoOptions(
            "homing",
            seed=3,
            strategy="jacobian",
            camera_preset="paper",
            quick_measure=True,
            out=tmp_path,
        )
    )
    assert s["converged"], s["message"]
    assert s["iterations"] <= 8
    assert np.linalg.norm(s["error_after"]["position_mm"]) < 0.3
    assert largest_angle(s["error_after"]) < 0.03
    # The given R_og is right here, and what the few noisy moves teach stays near it: over
    # seeds 1 to 6 the learned R_og is off by 0.36 to 2.09 deg (seed 3: 0.98 to 1.20 deg as the
    # last bits of the tracked corners change), where the tests above start 60 deg off.
    assert s["learned_rog_error_deg"] < 2.5


@pytest.mark.slow
def test_geodesic_and_jacobian_need_fewer_iterations(tmp_path: Path) -> None:
    runs = {
        st: run_demo(
            DemoOptions("homing", seed=1, strategy=st, quick_measure=True, out=tmp_path / st)
        )
        for st in ("paper", "geodesic", "jacobian")
    }
    for st, s in runs.items():
        assert s["converged"], (st, s["message"])
        assert np.linalg.norm(s["error_after"]["position_mm"]) < 0.2, st
    assert runs["geodesic"]["iterations"] < runs["paper"]["iterations"]
    assert 2 * runs["jacobian"]["iterations"] <= runs["paper"]["iterations"]
    # geodesic: whole-rotation twists first (no translation in them), then the paper's translations
    steps = [r.step for r in records(tmp_path / "geodesic", CommandRecord)]
    kinds = [st["kind"] for st in steps]
    assert kinds[0] == "twist" and "translate" in kinds
    assert all(k == "translate" for k in kinds[kinds.index("translate") :])
    assert all(np.allclose(st["delta_mm"], 0.0) for st in steps if st["kind"] == "twist")


@pytest.mark.slow
def test_quick_measure_waits_for_fresh_frames_only(tmp_path: Path) -> None:
    fixed = run_demo(DemoOptions("homing", seed=2, strategy="jacobian", out=tmp_path / "fixed"))
    quick = run_demo(
        DemoOptions("homing", seed=2, strategy="jacobian", quick_measure=True, out=tmp_path / "q")
    )
    assert fixed["converged"] and quick["converged"]
    assert quick["sim_time_s"] < 0.6 * fixed["sim_time_s"]
    moved = records(tmp_path / "q", MovedRecord)
    measures = records(tmp_path / "q", MeasureRecord)[1:]
    assert len(moved) == len(measures) and moved
    for mv, me in zip(moved, measures, strict=True):
        # no frame from before the motion ended (plus the vibration's settle) enters a window
        assert me.t_start >= mv.t_move + mv.duration_s


def estimate(std_mm: float, std_deg: float, n: int, depth_m: float = 0.5) -> PoseEstimate:
    T = np.eye(4)
    T[2, 3] = depth_m
    return PoseEstimate(
        T_cw=T,
        std_mm=np.array([std_mm / 2, std_mm, std_mm / 3]),
        std_deg=np.array([std_deg, 0.0, 0.0]),
        n_frames=n,
        n_total=n,
        n_missing=0,
        n_high_error=0,
        n_outliers=0,
        reprojection_rms_px=0.1,
    )


def test_measurement_noise() -> None:
    p = CorrectionParams()
    # 0.08 mm per frame over 40 frames of the WMA (n_eff = 3*40*41/(2*81) = 30.37)
    s_t, s_r = measurement_noise(estimate(0.08, 0.04, 40), "camera_fixed", p)
    assert s_t == pytest.approx(0.08e-3 / math.sqrt(30.37), rel=1e-3)
    assert s_r == pytest.approx(math.radians(0.04) / math.sqrt(30.37), rel=1e-3)
    # never below a tenth of the thresholds
    s_t, s_r = measurement_noise(estimate(0.0, 0.0, 40), "camera_fixed", p)
    assert (s_t, s_r) == pytest.approx((0.01e-3, math.radians(0.001)))
    # camera on the platform: c = -R^T t carries the rotation's noise times the distance
    s_t2, _ = measurement_noise(estimate(0.08, 0.04, 40, depth_m=2.0), "camera_on_platform", p)
    assert s_t2 > 2.0 * math.radians(0.04) / math.sqrt(30.37)


def test_jacobian_strategy_input_errors() -> None:
    st = Strategy("jacobian", CorrectionParams(), lever_m=(0.0, 0.0, -0.3))
    err = PoseError(E=exp([0.0, 0.0, 0.001]), euler_et=np.array([0, 0, -0.001]), dc_o=np.ones(3))
    with pytest.raises(cr.CablerefError, match="noise"):
        st.decide(err, noise=(float("nan"), 0.0))
    with pytest.raises(cr.CablerefError, match="noise"):
        st.decide(err, noise=(-1e-5, 0.0))
    step = st.decide(err, noise=(1e-5, 1e-5))
    assert step.kind == "twist"
    assert st.rog_error_deg == pytest.approx(0.0)
    with pytest.raises(cr.CablerefError, match="strategy"):
        Strategy("newton", CorrectionParams())


def supervisor(**kw: int) -> _core.Supervisor:
    rules = {"max_iterations": 40, "divergence_iterations": 3, "stall_iterations": 10, **kw}
    return _core.Supervisor(**rules)


def twist(delta_m: tuple[float, float, float]) -> _core.Step:
    return _core.Step(_core.StepKind.Twist, delta_m=delta_m, rotvec_rad=(0.0, 0.0, 1e-3))


def test_divergence_watch_by_phase() -> None:
    # geodesic: pure rotations (no translation) while the lever arm drags the position error up
    w = supervisor()

    def counts(step: _core.Step, errors: list[tuple[float, float]], start: int = 0) -> list[int]:
        out = []
        for i, (a, p) in enumerate(errors):
            w.decide(start + i, step, a, p)
            out.append(w.growing)
        return out

    assert counts(twist((0.0, 0.0, 0.0)), [(300, 0), (200, 90), (100, 180)]) == [0, 0, 0]
    # the orientation error of that phase growing is divergence
    assert counts(twist((0.0, 0.0, 0.0)), [(150, 0), (200, 0), (260, 0)], start=3) == [1, 2, 3]
    # a 6-DOF twist watches the larger of both; translations watch the position
    w = supervisor()
    assert counts(twist((1e-3, 0, 0)), [(5, 50), (60, 4), (70, 2)]) == [0, 1, 2]
    w = supervisor()
    translate = _core.Step(_core.StepKind.Translate, delta_m=(1e-3, 0.0, 0.0))
    assert counts(translate, [(0.5, p) for p in (40, 80, 2.0, 2.5)]) == [0, 1, 0, 0]
    assert _core.Supervisor.DIVERGENCE_FLOOR == 3.0


def test_supervisor_outcomes_in_order() -> None:
    rot = _core.Step(_core.StepKind.Rotate, axis=2, angle_rad=1e-3)
    converged = _core.Step(_core.StepKind.Converged)
    # converged first, even on a spent budget; then the budget
    w = supervisor(max_iterations=2)
    assert w.decide(2, converged, 0.1, 0.1).status == RunStatus.Converged
    assert w.decide(2, rot, 5.0, 5.0).status == RunStatus.MaxIterations
    v = w.decide(1, rot, 5.0, 5.0)
    assert (v.status, v.best, v.growing) == (None, None, None)
    # diverged: the rotation's error grew three times in a row above the floor
    w = supervisor()
    verdicts = [w.decide(i, rot, a, 0.5) for i, a in enumerate([10.0, 20.0, 30.0, 40.0])]
    assert [v.status for v in verdicts] == [None] * 3 + [RunStatus.Diverged]
    assert verdicts[-1].growing == 3
    # stalled: no new best in n corrections, reported with the best errors; before divergence
    w = supervisor(stall_iterations=2)
    verdicts = [w.decide(i, rot, a, 2.0) for i, a in enumerate([4.0, 5.0, 6.0])]
    assert [v.status for v in verdicts] == [None, None, RunStatus.Stalled]
    assert verdicts[-1].best == (4.0, 2.0)


def test_correction_defaults_are_the_cores() -> None:
    # one set of defaults: the core's named constants, the Python parameters and the cell files'
    core = _core.CorrectionParams()
    p = CorrectionParams()
    assert p.core().threshold_angle == core.threshold_angle == math.radians(0.01)
    assert p.core().threshold_position == core.threshold_position == 0.1e-3
    assert p.core().saturation_angle == core.saturation_angle == math.radians(3.0)
    assert p.core().saturation_position == core.saturation_position == 5e-3
    assert (core.jacobian_scale, core.jacobian_radius, core.noise_floor) == (0.5, 0.02, 0.1)
    assert ProcedureConfig().correction == p
    assert core.noise_floor_si() == (0.1 * 0.1e-3, 0.1 * math.radians(0.01))
    with pytest.raises(cr.CablerefError, match="jacobian_radius"):
        _core.CorrectionParams(jacobian_radius=0.0)
    with pytest.raises(cr.CablerefError, match="noise_floor"):
        _core.CorrectionParams(noise_floor=-0.1)


def test_strategies_are_the_cores() -> None:
    assert [s.label for s in _core.Strategy.variants()] == ["paper", "geodesic", "jacobian"]
    assert Strategy("geodesic", CorrectionParams()).kind == _core.Strategy.Geodesic


@pytest.mark.slow
def test_demo_keeps_the_cells_strategy(tmp_path: Path) -> None:
    # No --strategy: the cell file's strategy, not the paper's by default
    cell = tmp_path / "cell.toml"
    text = HOMING.read_text().replace('"../robots/', f'"{HOMING.parents[1]}/robots/')
    cell.write_text(text.replace('strategy = "paper"', 'strategy = "geodesic"'))
    s = run_demo(
        DemoOptions("homing", cell_file=cell, seed=1, quick_measure=True, out=tmp_path / "run")
    )
    assert s["strategy"] == "geodesic" and s["converged"]
    with pytest.raises(cr.CablerefError, match="--strategy"):
        run_demo(DemoOptions("homing", cell_file=cell, strategy="newton", out=tmp_path / "bad"))


def test_every_status_is_the_cores_and_named_once() -> None:
    statuses = RunStatus.all()
    labels = [s.label for s in statuses]
    assert len(set(labels)) == len(labels) == 15
    assert [RunStatus.from_label(x) for x in labels] == statuses
    assert {s for s in statuses if s.converged} == {RunStatus.Converged}
    with pytest.raises(cr.CablerefError, match='unknown run status "done".*converged'):
        RunStatus.from_label("done")
    # every incident the loop reports ends the run with a status of that one list
    assert _core.Incident.StopRequested.status == RunStatus.Halted
    assert _core.Incident.PlanRefused.status == RunStatus.Limits
    assert supervisor().on_incident(_core.Incident.LinkLost) == RunStatus.LinkLost


def test_the_supervisor_bounds_the_time_and_the_envelope() -> None:
    w = _core.Supervisor(
        max_iterations=40,
        divergence_iterations=3,
        stall_iterations=10,
        timeout_s=120.0,
        max_total_correction_mm=20.0,
        max_total_correction_deg=2.0,
    )
    assert not w.timed_out(120.0) and w.timed_out(120.5)
    start = np.array([0.1, -0.2, 1.0, 0.01, 0.02, -0.03])
    inside = start + [0.019, 0.0, 0.0, 0.0, 0.0, np.radians(1.9)]
    assert w.check_envelope(start, inside) is None
    far = w.check_envelope(start, start + [0.0, 0.0, -0.0201, 0.0, 0.0, 0.0])
    assert far is not None and far.quantity == "position"
    assert far.distance == pytest.approx(0.0201) and far.limit == pytest.approx(0.020)
    turned = w.check_envelope(start, start + [0.0, 0.0, 0.0, np.radians(2.05), 0.0, 0.0])
    assert turned is not None and turned.quantity == "orientation"
    assert np.degrees(turned.distance) == pytest.approx(2.05, abs=1e-9)
    # without bounds, nothing is refused
    assert supervisor().check_envelope(start, start + 100.0) is None
    assert not supervisor().timed_out(1e12)
