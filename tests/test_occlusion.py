"""Boards partly in view: the simulated camera's occlusion, ChArUco's partial corners, and a
referencing that goes on with 40 % of a ChArUco board hidden the whole run."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from _procedure_common import FACADE, HOMING, drifted, fast_cfg, reference
from _vision_common import board_pose
from cableref.base.errors import VisionError
from cableref.sim.cell import pose_difference
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor

CHARUCO = "charuco:10x7:26.1:19:DICT_5X5_100"  # the size of the cells' 9x6 chessboard


def _camera() -> Camera:
    k = np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 360.0], [0.0, 0.0, 1.0]])
    return Camera(k, np.array([-0.08, 0.02, 0.0, 0.0, 0.0]), (1280, 720))


def _view(spec: str, occlusion: float, seed: int = 1) -> np.ndarray:
    pat = Pattern.parse(spec)
    centre = np.array([4 * pat.square, 2.5 * pat.square, 0.0])
    T = board_pose(8.0, -5.0, 3.0, 0.45, centre)
    return render(
        pat,
        _camera(),
        T,
        blur_px=0.8,
        noise_std=1.5,
        jpeg_quality=85,
        rng=np.random.default_rng(seed),
        occlusion=occlusion,
    )


def test_charuco_partly_hidden_uses_the_corners_it_sees() -> None:
    sensor = PoseSensor(_camera(), CHARUCO)
    full = sensor.measure(_view(CHARUCO, 0.0))
    part = sensor.measure(_view(CHARUCO, 0.4))
    assert full is not None and part is not None
    assert full.n_corners == Pattern.parse(CHARUCO).n_corners
    # about 60 % of the corners remain, only those in the visible part of the board
    assert 0.45 * full.n_corners <= part.n_corners <= 0.7 * full.n_corners
    cut_x = 0.4 * 10 * 0.0261 - 0.0261  # the sheet's edge, board frame (squares from x = -s)
    assert np.all(part.object_points[:, 0] > cut_x)
    # the same pose, with a covariance that grows with the corners lost
    assert np.abs(part.t - full.t).max() < 5e-4
    assert np.trace(part.covariance[:3, :3]) > 1.3 * np.trace(full.covariance[:3, :3])
    assert np.trace(part.covariance[3:, 3:]) > 1.3 * np.trace(full.covariance[3:, 3:])


def test_a_hidden_chessboard_is_lost_not_mismeasured() -> None:
    sensor = PoseSensor(_camera(), "chessboard:9x6:26.1")
    assert sensor.measure(_view("chessboard:9x6:26.1", 0.0)) is not None
    assert sensor.measure(_view("chessboard:9x6:26.1", 0.3)) is None


@pytest.mark.parametrize("bad", [-0.1, 1.0, float("nan")])
def test_occlusion_out_of_range_is_refused(bad: float) -> None:
    with pytest.raises(VisionError, match="occlusion"):
        render(CHARUCO, _camera(), board_pose(0, 0, 0, 0.5, np.zeros(3)), occlusion=bad)


@pytest.mark.parametrize("cell", [HOMING, FACADE], ids=["homing", "facade"])
@pytest.mark.slow
def test_charuco_40_percent_hidden_converges(cell: Path, tmp_path: Path) -> None:
    cfg = fast_cfg(cell, strategy="jacobian", window_s=2.5)  # the paper's window
    sim = dataclasses.replace(cfg.sim, occlusion_fraction=0.4)
    cfg = cfg.with_overrides(pattern=Pattern.parse(CHARUCO), sim=sim)
    rt, target = drifted(cfg, d_mm=None)  # the cell's own perturbation (facade: 10 mm, 1 deg)
    n_seen = rt.sensor.measure(rt.source.latest().gray)
    assert n_seen is not None and n_seen.n_corners < 0.7 * cfg.pattern.n_corners
    res = reference(rt, target, tmp_path)
    assert res.converged, res.message
    dp, de = pose_difference(rt.sim.true_pose, rt.sim.truth.target_pose)
    assert np.abs(dp).max() < 0.3e-3
    assert np.degrees(np.abs(de)).max() < 0.02


@pytest.mark.slow
def test_a_moving_occluder_hides_corners_frame_by_frame(tmp_path: Path) -> None:
    cfg = fast_cfg(HOMING, strategy="jacobian", window_s=2.5)
    sim = dataclasses.replace(cfg.sim, occluder_width=0.3, occluder_period_s=2.0)
    charuco = cfg.with_overrides(pattern=Pattern.parse(CHARUCO), sim=sim)
    counts = {}
    for name, c in (("charuco", charuco), ("chessboard", cfg.with_overrides(sim=sim))):
        rt, _ = drifted(c, d_mm=(0, 0, 0), d_deg=(0, 0, 0))
        ms = [rt.sensor.measure(rt.source.latest().gray) for _ in range(60)]  # one sweep
        counts[name] = [0 if m is None else m.n_corners for m in ms]
    full = Pattern.parse(CHARUCO).n_corners
    # the ChArUco board is measured in every frame, with fewer corners while the bar crosses it
    assert min(counts["charuco"]) >= 6 and max(counts["charuco"]) == full
    assert min(counts["charuco"]) < 0.8 * full
    # the chessboard is lost while the bar is on it, and found when it is not
    assert 0 in counts["chessboard"] and 54 in counts["chessboard"]
    # and a referencing with the ChArUco board goes on through it
    rt, target = drifted(charuco, d_mm=None)
    res = reference(rt, target, tmp_path)
    assert res.converged, res.message
    dp, de = pose_difference(rt.sim.true_pose, rt.sim.truth.target_pose)
    assert np.abs(dp).max() < 0.3e-3 and np.degrees(np.abs(de)).max() < 0.02
