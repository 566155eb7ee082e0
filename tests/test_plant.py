"""The physical plant of the simulated cell (``[sim] plant``): its statics against closed forms,
the friction band, the platform's own vibration, the ``sim statics`` command and one referencing
run against it (docs/DESIGN.md, "The physical plant")."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cableref.base.clock import VirtualClock
from cableref.base.errors import ConfigError, KinematicsError
from cableref.robot import Robot
from cableref.robot.rotation import matrix_from_euler
from cableref.robot.trajectory import Trajectory
from cableref.sim.cell import SimCell, TruePlant
from cableref.sim.config import SimConfig
from cableref.sim.plant import PhysicalPlant, Play, cable_model, displaced
from cableref.sim.statics import (
    GRAVITY_M_S2,
    catenary_span,
    eigenfrequencies_hz,
    equilibrium,
    mass_matrix,
)

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robots" / "ipanema3.toml"
HOMING = ROOT / "examples" / "cells" / "homing.toml"
HOME = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
POSES = [HOME, np.array([0.4, -0.3, 1.3, 0.03, -0.02, 0.05])]


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.from_toml(ROBOT)


def ideal(**kw: object) -> SimConfig:
    """``[sim]`` without the seeded geometric errors: the physics alone."""
    base = {"anchor_sigma_mm": 0.0, "pulley_radius_sigma_mm": 0.0, "length_offset_sigma_mm": 0.0}
    return SimConfig(**{**base, **kw})  # type: ignore[arg-type]


def plant_of(robot: Robot, cfg: SimConfig) -> PhysicalPlant:
    return PhysicalPlant(robot, np.zeros(robot.n_cables), HOME, cfg, VirtualClock())


def test_plant_key_defaults_to_rigid_and_is_checked() -> None:
    assert SimConfig().plant == "rigid"
    with pytest.raises(ConfigError, match=r"sim\.plant: must be one of rigid, elastic, catenary"):
        SimConfig(plant="stretchy")
    with pytest.raises(ConfigError, match=r"sim\.cable_ea_n"):
        SimConfig(cable_ea_n=0.0)


@pytest.mark.parametrize("kind", ["elastic", "catenary"])
def test_weightless_stiff_cables_are_the_rigid_ik(robot: Robot, kind: str) -> None:
    # weight 0 and EA huge: the rest pose for the IK lengths of x is x itself, to 1e-9 m
    p = plant_of(robot, ideal(plant=kind, cable_ea_n=1e15, cable_weight_n_per_m=0.0))
    for x in POSES:
        got = p.solve(robot.ik(x), guess=x)
        assert np.abs(got.pose - x).max() < 1e-9
        assert not got.slack_cables


def exact_catenary_h(span: float, length: float, w: float) -> float:
    """H of an inextensible cable between level supports: ``L = (2H/w) sinh(w S / 2H)``."""
    lo, hi = 1e-2, 1e9
    for _ in range(200):  # bisection on a monotonic function of H
        mid = math.sqrt(lo * hi)
        if 2 * mid / w * math.sinh(w * span / (2 * mid)) > length:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def test_horizontal_cable_sags_as_the_exact_catenary() -> None:
    span, length, w = 10.0, 10.2, 0.8
    h, v, s0, sag = catenary_span(span, 0.0, length, 1e15, w)
    h_exact = exact_catenary_h(span, length, w)
    assert h == pytest.approx(h_exact, rel=1e-9)
    assert sag == pytest.approx(h_exact / w * (math.cosh(w * span / (2 * h_exact)) - 1), abs=1e-9)
    assert v == pytest.approx(w * length / 2, rel=1e-12)  # each support carries half the weight
    # elastic, level supports (Irvine): S = H L/EA + (2H/w) asinh(w L / 2H),
    # sag = (H/w)(sqrt(1 + (w L / 2H)^2) - 1) + w L^2 / (8 EA)
    ea = 2.4e5
    h, v, s0, sag = catenary_span(span, 0.0, 9.99, ea, w)
    q = w * s0 / (2 * h)
    assert h * s0 / ea + 2 * h / w * math.asinh(q) == pytest.approx(span, abs=1e-10)
    assert sag == pytest.approx(h / w * (math.sqrt(1 + q * q) - 1) + w * s0**2 / (8 * ea), abs=1e-9)


@pytest.mark.parametrize("kind", ["elastic", "catenary"])
def test_equilibrium_balances_the_weight(robot: Robot, kind: str) -> None:
    cfg = ideal(plant=kind, payload_mass_kg=5.0, payload_position_m=(0.1, 0.0, -0.2))
    p = plant_of(robot, cfg)
    for x in POSES:
        st = p.solve(robot.ik(x), guess=x)
        assert st.residual_n < 1e-9
        assert st.pose[2] < x[2] - 1e-3  # the platform sinks under its weight
        # the wrench again, from the forces and the anchors of the IK (N, N m about P)
        d = robot.ik_details(st.pose)
        arms = d.platform_points - st.pose[:3]
        m = p.model.mass_kg
        g = np.array([0.0, 0.0, -m * GRAVITY_M_S2])
        com = matrix_from_euler(st.pose[3:]) @ np.asarray(p.model.com_m)
        force = st.force_n.sum(axis=0) + g
        moment = np.cross(arms, st.force_n).sum(axis=0) + np.cross(com, g)
        assert np.abs(force).max() < 1e-9 and np.abs(moment).max() < 1e-9
        if kind == "catenary":
            assert (st.sag_m > 0).all() and (st.sag_m < 0.01).all()
            assert (st.tension_pulley_n != st.tension_platform_n).all()


def test_equilibrium_is_an_energy_minimum(robot: Robot) -> None:
    cfg = ideal(plant="elastic")
    p = plant_of(robot, cfg)
    l0 = p.unstrained(robot.ik(POSES[1]))
    st = equilibrium(robot, l0, POSES[1], p.model)
    ea, m = cfg.cable_ea_n, p.model.mass_kg

    def energy(e: np.ndarray) -> float:
        """The cables' elastic energy and the weight's potential (the core not involved)."""
        x = displaced(st.pose, e)
        stretch = np.maximum(robot.ik(x) - l0, 0.0)
        z_com = x[2] + (matrix_from_euler(x[3:]) @ np.asarray(p.model.com_m))[2]
        return float((ea / (2 * l0) * stretch**2).sum() + m * GRAVITY_M_S2 * z_com)

    u0 = energy(np.zeros(6))
    rng = np.random.default_rng(1)
    for _ in range(20):
        e = rng.normal(0.0, 1e-4, 6)
        assert energy(e) > u0
    # its Hessian is the stiffness matrix: symmetric, positive definite
    k = st.stiffness
    assert np.abs(k - k.T).max() < 1e-6 * np.abs(k).max()
    assert np.linalg.eigvalsh(k).min() > 0
    h = 1e-5
    for i in range(3):
        e = np.zeros(6)
        e[i] = h
        second = (energy(e) - 2 * u0 + energy(-e)) / h**2
        assert second == pytest.approx(k[i, i], rel=1e-3)


def test_slack_cable_is_reported_and_no_equilibrium_is_an_error(robot: Robot) -> None:
    p = plant_of(robot, ideal(plant="elastic"))
    lengths = robot.ik(HOME)
    lengths[5] += 0.05  # 5 cm more than the pretension takes up
    st = p.solve(lengths, guess=HOME)
    assert st.slack_cables == [5]
    assert st.tension_platform_n[5] == 0.0
    with pytest.raises(KinematicsError, match=r"no equilibrium.*slack cables: 0, 1, 2, 3"):
        p.solve(robot.ik(HOME) + 1.0, guess=HOME)  # every cable a metre too long


def test_friction_band_lags_by_up_to_the_band() -> None:
    play = Play(np.array([1e-4]), np.array([0.0]))
    assert play.apply(np.array([1.0]))[0] == 1.0
    assert play.apply(np.array([1.00005]))[0] == 1.0  # inside the band: nothing moves
    assert play.apply(np.array([1.001]))[0] == pytest.approx(1.0009)  # dragged, lagging by it
    assert play.apply(np.array([1.00095]))[0] == pytest.approx(1.0009)  # back: stuck again
    assert play.apply(np.array([1.0]))[0] == pytest.approx(1.0001)


def test_cell_builds_the_plant_the_key_names() -> None:
    class Setup:  # the parts of a cell config the simulator reads
        def __init__(self, sim: SimConfig) -> None:
            from cableref.app.cell import load_cell

            base = load_cell(HOMING)
            self.path, self.robot, self.camera = base.path, base.robot, base.camera
            self.pattern, self.mounting, self.r_og_deg = base.pattern, base.mounting, base.r_og_deg
            self.sim = sim

    rigid = SimCell(Setup(SimConfig()), VirtualClock())  # type: ignore[arg-type]
    assert isinstance(rigid.plant, TruePlant)
    cell = SimCell(Setup(SimConfig(plant="catenary", vibration_mm=0.3)), VirtualClock())  # type: ignore[arg-type]
    assert isinstance(cell.plant, PhysicalPlant)
    assert cell.history.vibration[0] == 0.0  # the modes replace the scripted vibration
    cell.set_commanded(HOME)
    rest = cell.true_pose
    target = HOME + np.array([0.02, 0.0, 0.01, 0.0, 0.0, 0.0])
    traj = Trajectory(cell.nominal, HOME, target, duration=0.4)
    cell.controller.move_along(traj)
    t_end = cell.clock.now() + traj.duration
    end = cell.true_pose
    assert np.abs(end - rest)[:3].max() > 5e-3
    ringing = [cell.history.at(t_end + dt) - end for dt in np.arange(0.0, 0.5, 0.002)]
    assert max(np.abs(r[:3]).max() for r in ringing) > 1e-7  # a fast move leaves it ringing
    assert np.array_equal(cell.history.at(t_end + 60.0), end)  # ... then it is still again
    # the ringing's frequency is the lowest modes' (zero crossings of the dominant component)
    freqs = eigenfrequencies_hz(cell.plant.last.stiffness, mass_matrix(end, cell.plant.model))  # type: ignore[union-attr]
    assert 0.5 < freqs[0] < freqs[-1] < 200


def test_model_of_platform_and_payload() -> None:
    m = cable_model(
        ideal(platform_mass_kg=30.0, payload_mass_kg=10.0, payload_position_m=(0, 0, -0.4))
    )
    assert m.mass_kg == 40.0
    assert m.com_m == pytest.approx((0.0, 0.0, -0.1))
    assert m.inertia_kg_m2[0] > 6.3 and m.inertia_kg_m2[2] == pytest.approx(5.7)


def _cell_file(tmp: Path, sim_lines: str, procedure_lines: str = "") -> Path:
    text = HOMING.read_text()
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{ROBOT.as_posix()}"')
    text = text.replace("[sim]\n", "[sim]\n" + sim_lines)
    text = text.replace("[procedure]\n", "[procedure]\n" + procedure_lines)
    p = tmp / "cell.toml"
    p.write_text(text)
    return p


@pytest.mark.cli
@pytest.mark.slow
def test_sim_statics_command(tmp_path: Path) -> None:
    cell = _cell_file(tmp_path, 'plant = "catenary"\n')
    p = subprocess.run(
        [sys.executable, "-m", "cableref", "sim", "statics", "--cell", str(cell)]
        + ["--pose", "0", "-0.1", "1", "0", "0", "2", "--deg", "--ideal", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["plant"] == "catenary"
    assert out["pose"][1] == -0.1 and out["pose"][5] == pytest.approx(math.radians(2))
    assert len(out["tension_n"]) == 8 and min(out["tension_n"]) > 0
    assert out["error_mm"][2] < -1.0  # it sinks under its weight
    assert all(0 < s < 10 for s in out["sag_mm"])
    assert len(out["eigenfrequencies_hz"]) == 6 and out["slack_cables"] == []
    bad = subprocess.run(
        [sys.executable, "-m", "cableref", "sim", "statics", "--cell", str(cell)]
        + ["--pose", "0", "0", "1", "0", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_final_approach_from_one_side_ends_where_the_band_does_not_matter() -> None:
    # with a friction band, the rest pose depends on where a move came from; a final approach
    # along one direction (the procedure's approach_mm) ends at the same pose from either side
    from cableref.procedure.controller import approach_legs

    class Setup:
        def __init__(self) -> None:
            from cableref.app.cell import load_cell

            base = load_cell(HOMING)
            self.path, self.robot, self.camera = base.path, base.robot, base.camera
            self.pattern, self.mounting, self.r_og_deg = base.pattern, base.mounting, base.r_og_deg
            self.sim = SimConfig(plant="catenary", hysteresis_mm=0.2)

    target = HOME + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.001])
    ends: dict[tuple[float, float], np.ndarray] = {}
    for approach_m in (0.0, 0.004):
        for side in (-1.0, 1.0):
            cell = SimCell(Setup(), VirtualClock())  # type: ignore[arg-type]
            ctl = cell.controller
            cell.set_commanded(HOME + side * np.array([0.004, 0.003, 0.005, 0.0, 0.0, 0.0]))
            traj = Trajectory(cell.nominal, ctl.commanded_pose(), target, duration=0.5)
            for leg in approach_legs(ctl, traj, approach_m, (0.0, 0.0, 1.0)):
                ctl.move_along(leg)
                ctl.wait_idle(5.0)
            assert np.allclose(ctl.commanded_pose(), target, atol=1e-12)
            ends[(approach_m, side)] = cell.true_pose
    apart = np.abs(ends[(0.0, -1.0)] - ends[(0.0, 1.0)])[:3].max()
    assert apart > 2e-5  # the band shows: tens of micrometres apart
    assert np.abs(ends[(0.004, -1.0)] - ends[(0.004, 1.0)]).max() < 1e-9


def test_approach_direction_is_checked() -> None:
    from cableref.procedure.config import ProcedureConfig

    assert ProcedureConfig(approach_direction=(0.0, 0.0, 2.0)).approach_direction == (0, 0, 1)
    with pytest.raises(ConfigError, match="procedure.approach_direction"):
        ProcedureConfig(approach_direction=(0.0, 0.0, 0.0))


def test_replaced_config_checks_itself() -> None:
    with pytest.raises(ConfigError, match="sim.hysteresis_mm"):
        dataclasses.replace(SimConfig(), hysteresis_mm=-1.0)


def test_creep_and_thermal_drift_move_the_platform_over_time(robot: Robot) -> None:
    lengths = robot.ik(HOME)
    drift = {}
    for key, kw in [
        ("none", {}),
        ("creep", {"creep_per_h_per_kn": 1e-3}),
        ("thermal", {"thermal_drift_k_per_h": 2.0}),
    ]:
        clock = VirtualClock()
        p = PhysicalPlant(
            robot,
            np.zeros(8),
            HOME,
            ideal(plant="elastic", **kw),
            clock,  # type: ignore[arg-type]
        )
        p.command_lengths(lengths)
        before = p.pose.copy()
        clock.sleep(3600.0)
        p.command_lengths(lengths)
        drift[key] = np.abs(p.pose - before)[:3].max()
    assert drift["none"] < 1e-12  # off by default: nothing drifts
    assert 1e-5 < drift["creep"] < 0.01  # 1e-3 per h per kN at ~0.4 kN: mm-scale stretch
    assert 1e-6 < drift["thermal"] < 1e-3  # 2 K of a steel frame about 17 m wide
