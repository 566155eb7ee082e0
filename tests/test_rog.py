"""R_og from probe moves (issue 8, item 3) on the simulated cell, with a virtual clock."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import cableref as cr
from cableref.app.cell import CellConfig, load_cell
from cableref.app.demo import DemoOptions, run_demo
from cableref.base.clock import VirtualClock
from cableref.base.errors import ProcedureError, TrajectoryError
from cableref.procedure.controller import move_to
from cableref.procedure.rig import Rig
from cableref.procedure.rog import estimate_rog, kabsch
from cableref.robot.rotation import angle_between, exp, matrix_from_euler
from cableref.sim.cell import SimCell
from cableref.vision import PoseSensor
from cableref.vision.filters import procedure_pose

ROOT = Path(__file__).resolve().parents[1]
CELLS = ROOT / "examples" / "cells"

# More than 10 deg between the R_og the procedure is given and the truth: the brief's [8, -6, 12]
# for the facade. Homing takes a tilt that keeps the board (which nearly fills the 720 px height
# of the image) in view also when the simulator turns the camera itself by the error.
ROG_ERROR = {"homing": (-3.0, 3.0, -12.0), "facade": (8.0, -6.0, 12.0)}


def given_rog(cell: SimCell) -> np.ndarray:
    """The R_og the procedure would work with (off the truth ``T_OG`` by ``rog_error_deg``)."""
    given = getattr(cell, "R_og_given", None)
    return np.asarray(cell.config.R_og if given is None else given)


def cell_config(scenario: str, seed: int = 0, window_s: float = 1.0) -> CellConfig:
    cfg = load_cell(CELLS / f"{scenario}.toml")
    return cfg.with_overrides(
        sim=dataclasses.replace(cfg.sim, rog_error_deg=ROG_ERROR[scenario], seed=seed),
        procedure=dataclasses.replace(cfg.procedure, window_s=window_s),
    )


def installed_cell(cfg: CellConfig) -> tuple[SimCell, VirtualClock]:
    """A cell whose true platform stands at the target (as after the demo's installation)."""
    clock = VirtualClock()
    cell = SimCell(cfg, clock)
    cell.place_true(cell.controller.commanded_pose())
    clock.sleep(cfg.procedure.settle_s)
    return cell, clock


def rig_of(cfg: CellConfig, cell: SimCell, clock: VirtualClock, **kw: Any) -> Rig:
    """The simulated cell's rig (``kw``: fields instead of the cell's)."""
    parts: dict[str, Any] = {
        "proc": cfg.procedure,
        "limits": cfg.limits,
        "mounting": cfg.mounting,
        **kw,
    }
    return Rig(cell.controller, cell.camera, PoseSensor(cfg.camera, cfg.pattern), clock, **parts)


def run_estimate(cfg: CellConfig, **kw: Any) -> tuple[SimCell, Any, np.ndarray]:
    cell, clock = installed_cell(cfg)
    start = cell.controller.commanded_pose()
    est = estimate_rog(rig_of(cfg, cell, clock), **kw)
    return cell, est, start


def test_kabsch_weights_and_bad_input() -> None:
    rng = np.random.default_rng(4)
    R = exp(rng.normal(size=3))
    a = rng.normal(size=(6, 3))
    b = a @ R
    bad = b.copy()
    bad[5] = [3.0, -2.0, 1.0]  # an outlier, weighted out
    w = np.array([1.0, 2.0, 0.5, 1.0, 1.0, 0.0])
    np.testing.assert_allclose(kabsch(bad, a, w), R, atol=1e-12)
    assert np.abs(kabsch(bad, a) - R).max() > 1e-3
    with pytest.raises(cr.CablerefError, match="observed against"):
        kabsch(b[:3], a)
    with pytest.raises(cr.CablerefError, match="weights"):
        kabsch(b, a, w[:2])
    with pytest.raises(cr.CablerefError, match="not finite"):
        kabsch(np.full((3, 3), np.nan), a[:3])


@pytest.mark.parametrize("scenario", ["homing", "facade"])
def test_translation_moves_c_by_rog_transpose(scenario: str) -> None:
    # The model behind the estimate, on the simulator's ground truth (no camera): a pure
    # translation d of the commanded pose moves c (P' in G) by R_og^T d, in both mountings, up to
    # the model errors of the true robot (a few per mille).
    cfg = cell_config(scenario)
    cell, _ = installed_cell(cfg)
    x0 = cell.controller.commanded_pose()
    R_og = cell.T_OG[:3, :3]

    def c_true() -> np.ndarray:
        return procedure_pose(cell.T_cw_true(cell.true_pose), cfg.mounting)[0]

    c0 = c_true()
    off_given = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            d = np.zeros(3)
            d[axis] = sign * 0.005
            move_to(cell.controller, np.r_[x0[:3] + d, x0[3:]], limits=cfg.limits)
            dc = c_true() - c0
            assert np.linalg.norm(dc - R_og.T @ d) < 0.01 * 0.005
            off_given.append(np.linalg.norm(dc - given_rog(cell).T @ d))
    # ... and not by the given R_og, which is more than 10 deg off
    assert max(off_given) > 0.15 * 0.005


def test_kabsch_recovers_a_rotation() -> None:
    rng = np.random.default_rng(3)
    R = exp(rng.normal(size=3))
    a = rng.normal(size=(8, 3))
    b = a @ R  # rows R^T a_i: observed = R^T commanded
    np.testing.assert_allclose(kabsch(b, a), R, atol=1e-12)
    # two vectors span a plane: enough, and still det +1 (not the reflection)
    Rk = kabsch(b[:2], a[:2])
    assert np.linalg.det(Rk) == pytest.approx(1.0)
    np.testing.assert_allclose(Rk, R, atol=1e-12)
    with pytest.raises(cr.CablerefError, match="degenerate"):
        kabsch(b[:1], a[:1])


@pytest.mark.parametrize("scenario", ["homing", "facade"])
@pytest.mark.slow
def test_estimate_within_half_a_degree(scenario: str) -> None:
    cfg = cell_config(scenario)
    cell, est, start = run_estimate(cfg)
    R_true = cell.T_OG[:3, :3]
    assert math.degrees(angle_between(given_rog(cell), R_true)) > 10.0
    err = math.degrees(angle_between(est.R_og, R_true))
    assert err < 0.5, est.to_dict()
    # the spread is conservative: it counts the platform's and the camera's scale errors too
    assert 0.0 < est.spread_deg < 1.0
    assert est.residual_mm < 0.2
    assert est.scale == pytest.approx(1.0, abs=0.03)
    np.testing.assert_allclose(matrix_from_euler(np.radians(est.euler_deg)), est.R_og, atol=1e-12)
    assert np.linalg.det(est.R_og) == pytest.approx(1.0)
    # six probes, +-5 mm along x, y, z of H_O, observed as R_og^T d in G (up to a few per cent:
    # the true platform's response and the camera's scale)
    assert len(est.probes) == 6
    for d, dc in est.probes:
        assert np.linalg.norm(d) == pytest.approx(0.005)
        assert np.linalg.norm(R_true @ dc - d) < 0.04 * 0.005
    # back at the start pose
    np.testing.assert_allclose(cell.controller.commanded_pose(), start, atol=1e-12)
    d = est.to_dict()
    assert set(d) >= {"R_og", "euler_deg", "spread_deg", "probes", "residual_mm"}


@pytest.mark.slow
def test_estimate_with_rotation_probes_and_repeats() -> None:
    cfg = cell_config("facade", window_s=0.3)
    cell, est, start = run_estimate(cfg, rotate_probes=True, repeats=2, step_deg=1.0)
    assert len(est.probes) == 12 and len(est.rotation_probes) == 12
    assert est.repeats == 2
    assert math.degrees(angle_between(est.R_og, cell.T_OG[:3, :3])) < 0.5
    assert 0.0 < est.residual_deg < 0.1
    np.testing.assert_allclose(cell.controller.commanded_pose(), start, atol=1e-12)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"step_m": 0.0}, "step_m"),
        ({"step_m": -0.005}, "step_m"),
        ({"step_m": math.nan}, "step_m"),
        ({"step_m": 0.5}, "step_m"),
        ({"repeats": 0}, "repeats"),
        ({"step_deg": 0.0}, "step_deg"),
        ({"mounting": "camera_on_the_wall"}, "mounting"),
    ],
)
def test_bad_input_refused_before_moving(kw: dict[str, Any], match: str) -> None:
    cfg = cell_config("homing")
    clock = VirtualClock()
    cell = SimCell(cfg, clock)
    kw = dict(kw)
    mounting = {k: kw.pop(k) for k in ("mounting",) if k in kw}
    with pytest.raises(cr.CablerefError, match=match):
        estimate_rog(rig_of(cfg, cell, clock, **mounting), **kw)
    assert cell.controller.moves == 0 and cell.camera.frames == 0


def test_refused_probe_returns_to_start(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = cell_config("homing", window_s=0.5)
    cell, clock = installed_cell(cfg)
    start = cell.controller.commanded_pose()
    real = cell.controller.move_along
    calls = []

    def move_along(traj: Any) -> None:
        calls.append(traj)
        if len(calls) == 3:  # the third probe (+y) leaves the limits
            raise TrajectoryError("cable 4: too long at t = 0.1 s")
        real(traj)

    monkeypatch.setattr(cell.controller, "move_along", move_along)
    with pytest.raises(ProcedureError, match=r"probe \+y"):
        estimate_rog(rig_of(cfg, cell, clock))
    np.testing.assert_allclose(cell.controller.commanded_pose(), start, atol=1e-12)


@pytest.mark.slow
def test_demo_with_estimated_rog_converges(tmp_path: Path) -> None:
    # the homing cell with a shorter measurement window (a test cell file next to tmp_path)
    text = (CELLS / "homing.toml").read_text(encoding="utf-8")
    robot = (CELLS.parent / "robots" / "ipanema3.toml").as_posix()
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{robot}"')
    text = text.replace("window_s = 2.5", "window_s = 0.5")
    cell_file = tmp_path / "homing.toml"
    cell_file.write_text(text, encoding="utf-8")
    assert load_cell(cell_file).procedure.window_s == 0.5

    s = run_demo(
        DemoOptions(
            "homing",
            cell_file=cell_file,
            rog_error_deg=list(ROG_ERROR["homing"]),
            estimate_rog=True,
            out=tmp_path / "run",
        )
    )
    assert s["converged"], s
    assert s["rog_estimate_error_deg"] < 0.5
    assert 0.0 < s["rog_estimate_spread_deg"] < 1.0
    assert s["rog_error_deg"] == list(ROG_ERROR["homing"])
    pos_mm = np.abs(s["error_after"]["position_mm"])
    assert pos_mm.max() < 0.3
