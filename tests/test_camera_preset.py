"""The camera presets: the paper's wireless camera measured against its stated repeatability,
the platform vibration after a move, and the procedure under that camera."""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cableref.app.cell import load_cell
from cableref.app.demo import DemoOptions, eq16_norms, run_demo
from cableref.app.repeatability import measure_repeatability
from cableref.base.clock import VirtualClock
from cableref.base.errors import ConfigError
from cableref.procedure.controller import move_to
from cableref.sim.cell import SimCell
from cableref.vision import PoseSensor, procedure_pose

ROOT = Path(__file__).resolve().parents[1]
HOMING = ROOT / "examples" / "cells" / "homing.toml"


@pytest.fixture(scope="module")
def paper_500() -> dict:  # type: ignore[type-arg]
    return measure_repeatability("paper", 0.5, frames=30)


def _cell_file(tmp_path: Path, sim_extra: str = "", source: str = "sim") -> Path:
    text = HOMING.read_text(encoding="utf-8")
    robot = (HOMING.resolve().parent / "../robots/ipanema3.toml").resolve()
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{robot.as_posix()}"')
    text = text.replace('source = "sim"', f'source = "{source}"', 1)
    text = text.replace("[sim]\n", f"[sim]\n{sim_extra}\n", 1)
    p = tmp_path / "cell.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_presets_in_config(tmp_path: Path) -> None:
    d = load_cell(HOMING)  # the cell as written: unchanged
    assert d.sim.camera == "default" and d.camera.image_size == (1280, 720)
    assert (d.sim.noise_std, d.sim.jpeg_quality, d.sim.vibration_mm, d.sim.jitter_px) == (
        1.5,
        85,
        0.0,
        0.0,
    )
    p = load_cell(HOMING, camera_preset="paper")
    assert p.sim.camera == "paper" and p.camera.image_size == (640, 480)
    assert p.sim.noise_std > d.sim.noise_std and p.sim.jpeg_quality < d.sim.jpeg_quality
    assert p.sim.vibration_mm > 0 and p.sim.delay_s == 1.5
    # in the file; its own tuning keys win over the preset; the override wins over the file
    f = load_cell(_cell_file(tmp_path, 'camera = "paper"\nvibration_mm = 0.0'))
    assert f.camera.image_size == (640, 480) and f.sim.vibration_mm == 0.0
    assert load_cell(f.path, camera_preset="default").camera.image_size == (1280, 720)
    with pytest.raises(ConfigError, match="sim.camera: must be one of default, paper"):
        load_cell(_cell_file(tmp_path, 'camera = "webcam"'))
    with pytest.raises(ConfigError, match="sim.vibration_decay_s: must be > 0"):
        load_cell(_cell_file(tmp_path, "vibration_decay_s = 0.0"))
    with pytest.raises(ConfigError, match="needs camera.source = 'sim'"):
        load_cell(_cell_file(tmp_path, 'camera = "paper"', source="frames/"))


def test_paper_preset_has_the_papers_repeatability(paper_500: dict) -> None:  # type: ignore[type-arg]
    # Paper, section 4: about 0.1 mm per position component, 0.01 to 0.1 deg per angle, at 400
    # to 600 mm. Measured here per frame (1 sigma) at 500 mm.
    r = paper_500
    assert r["missing"] == 0 and 480 < r["distance_mm"] < 520
    pos, ang = np.array(r["per_frame"]["position_mm"]), np.array(r["per_frame"]["angle_deg"])
    assert np.all((pos > 0.02) & (pos < 0.3)), pos
    assert 0.05 < pos.max() < 0.2, pos  # depth, along the optical axis
    assert np.all((ang > 0.005) & (ang < 0.15)), ang
    assert ang.max() > 0.02, ang


@pytest.mark.slow
def test_default_preset_is_much_better(paper_500: dict) -> None:  # type: ignore[type-arg]
    d = measure_repeatability("default", 0.5, frames=30)
    for key in ("position_mm", "angle_deg"):
        assert max(d["per_frame"][key]) * 4 < max(paper_500["per_frame"][key]), key


def test_vibration_after_a_move_dies_out_within_settle() -> None:
    cfg = load_cell(HOMING, camera_preset="paper")
    clock = VirtualClock()
    cell = SimCell(cfg, clock)
    cmd = cell.controller.commanded_pose()
    move_to(cell.controller, cmd + [0.002, 0, 0, 0, 0, 0], limits=cfg.limits)
    t_end = clock.now()
    truth = cell.true_pose
    h = cell.history

    def dev(t: float) -> float:
        return float(np.linalg.norm(h.at(t)[:3] - truth[:3]) * 1000.0)

    ringing = max(dev(t_end + dt) for dt in np.arange(0.0, 1.0, 0.02))
    assert 0.1 < ringing <= cfg.sim.vibration_mm + 1e-9
    assert dev(t_end + cfg.procedure.settle_s) < 0.01
    assert dev(t_end + 5.0) == 0.0  # exactly settled: the camera's render cache works again
    # along the motion (x), and the ground truth itself never rings
    v = h.at(t_end + 0.15) - truth
    assert abs(v[0]) > 10 * max(abs(v[1]), abs(v[2]))
    np.testing.assert_array_equal(h.poses[-1], truth)

    # The camera shows it (1.5 s late): frames captured just after the move spread more than
    # the same number after settling.
    sensor = PoseSensor(cfg.camera, cfg.pattern)

    def xs(n: int) -> np.ndarray:
        out = []
        for _ in range(n):
            m = sensor.measure(cell.camera.latest().gray)
            assert m is not None
            out.append(procedure_pose(m.T_cw, cfg.mounting)[0][:2] * 1000.0)
        return np.array(out)

    clock.sleep(t_end + cfg.sim.delay_s - clock.now())
    early = xs(12)
    clock.sleep(cfg.procedure.settle_s)
    late = xs(12)
    spread_early = np.linalg.norm(early - early.mean(axis=0), axis=1).max()
    spread_late = np.linalg.norm(late - late.mean(axis=0), axis=1).max()
    assert spread_early > 0.1 and spread_early > 2 * spread_late, (spread_early, spread_late)


@pytest.mark.parametrize("quick", [False, True], ids=["fixed-settle", "timestamps"])
@pytest.mark.slow
def test_homing_with_the_paper_camera(quick: bool) -> None:
    with tempfile.TemporaryDirectory() as d:
        s = run_demo(
            DemoOptions("homing", seed=0, out=d, camera_preset="paper", quick_measure=quick)
        )
    assert s["camera_preset"] == "paper"
    assert s["status"] == "converged", s["message"]
    assert s["iterations"] <= 15
    pos, ang = eq16_norms(s["error_after"])
    # The paper reached 0.4 mm / 0.02 deg; its thresholds act on the camera's measurement, so the
    # truth is off by the camera's window repeatability (a few hundredths of a mm, 0.01 deg).
    assert pos < 0.2 and ang < 0.03, s["error_after"]


def test_paper_camera_without_vibration_unchanged_path() -> None:
    cfg = load_cell(HOMING, camera_preset="paper")
    cfg = cfg.with_overrides(sim=replace(cfg.sim, vibration_mm=0.0))
    cell = SimCell(cfg, VirtualClock())
    cell.history.add(1.0, cell.true_pose + 0.001)
    assert np.array_equal(cell.history.at(1.1), cell.history.poses[-1])
