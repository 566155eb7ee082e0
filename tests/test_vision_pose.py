"""Pose accuracy and repeatability on boards rendered at known poses (1280 x 720)."""

from __future__ import annotations

import numpy as np
import pytest

from _vision_common import board_pose, pose_error
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor, aggregate

PAT = Pattern.parse("chessboard:9x6:26.1")
CENTRE = np.array([4 * PAT.square, 2.5 * PAT.square, 0.0])


@pytest.fixture(scope="module")
def camera() -> Camera:
    return Camera(
        camera_matrix=[[1000.0, 0, 641.3], [0, 1001.0, 357.8], [0, 0, 1]],
        dist_coeffs=[-0.12, 0.06, 0.0004, -0.0003, 0.0],
        image_size=(1280, 720),
    )


POSES = [  # tilt about camera x, tilt about camera y, roll about the board normal (deg), distance
    (0, 0, 0, 0.50),
    (0, 0, 180, 0.40),
    (30, 0, 90, 0.45),
    (0, -30, -90, 0.55),
    (20, 20, 180, 0.60),
    (-25, 10, 37, 0.50),
]


@pytest.mark.parametrize("method", ["iterative", "ippe"])
def test_known_poses(camera: Camera, method: str) -> None:
    sensor = PoseSensor(camera, PAT, method=method)  # type: ignore[arg-type]
    rng = np.random.default_rng(3)
    for tx, ty, roll, dist in POSES:
        T = board_pose(tx, ty, roll, dist, CENTRE)
        T[:3, 3] += rng.uniform(-0.03, 0.03, 3) * [1, 1, 0]
        m = sensor.measure(render(PAT, camera, T, blur_px=0.7, noise_std=1.0, rng=rng))
        assert m is not None, (tx, ty, roll, dist)
        dt, ang = pose_error(m.T_cw, T)
        assert dt <= 0.1 and ang <= 0.05, (tx, ty, roll, dist, dt, ang)
        assert m.n_corners == 54 and m.reprojection_rms_px < 0.2
        cov = m.covariance
        assert cov.shape == (6, 6) and np.allclose(cov, cov.T)
        assert np.all(np.linalg.eigvalsh(cov) > 0)
        # the Jacobian's 1-sigma is small but not absurd
        assert np.all(m.std_mm < 0.2) and np.all(m.std_mm > 1e-4)


def test_repeatability_over_30_noisy_frames(camera: Camera) -> None:
    T = board_pose(15, -20, 160, 0.5, CENTRE)
    rng = np.random.default_rng(11)
    sensor = PoseSensor(camera, PAT, roi_tracking=True)
    frames = [
        sensor.measure(render(PAT, camera, T, blur_px=0.8, noise_std=2.0, jpeg_quality=90, rng=rng))
        for _ in range(30)
    ]
    assert all(f is not None for f in frames)
    est = aggregate(frames)
    assert est.n_frames >= 27 and est.n_total == 30
    assert np.all(est.std_mm <= 0.05), est.std_mm
    assert np.all(est.std_deg <= 0.01), est.std_deg
    assert np.all(est.std_mm > 0)  # the noise is really there
    dt, ang = pose_error(est.T_cw, T)
    assert dt <= 0.1 and ang <= 0.05
    # the per-frame covariance agrees with the spread in order of magnitude
    predicted = np.mean([f.std_mm for f in frames if f is not None], axis=0)
    assert np.all(predicted < 10 * est.std_mm) and np.all(predicted > 0.1 * est.std_mm)


def test_board_out_of_view_and_behind(camera: Camera) -> None:
    sensor = PoseSensor(camera, PAT)
    T = board_pose(0, 0, 0, 0.5, CENTRE)
    T[0, 3] += 1.0  # far to the side
    assert sensor.measure(render(PAT, camera, T)) is None
    back = board_pose(0, 180, 0, 0.5, CENTRE)  # printed side facing away
    img = render(PAT, camera, back)
    assert img.std() == 0 and sensor.measure(img) is None
