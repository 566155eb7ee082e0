"""WMA filter, window aggregation, rotation averaging and the procedure's (c, R_gp)."""

from __future__ import annotations

import numpy as np
import pytest

from _vision_common import rot
from cableref.base.errors import VisionError
from cableref.vision import (
    PoseMeasurement,
    WMAFilter,
    aggregate,
    mean_rotation,
    procedure_pose,
    wma,
)


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _meas(T: np.ndarray, rms: float = 0.1) -> PoseMeasurement:
    return PoseMeasurement(
        T_cw=T,
        rvec=np.zeros(3),
        tvec=T[:3, 3],
        reprojection_rms_px=rms,
        n_corners=54,
        covariance=np.eye(6) * 1e-10,
        image_points=np.zeros((0, 2)),
        object_points=np.zeros((0, 3)),
    )


def test_wma_weights_newest_most() -> None:
    poses = [_T(np.eye(3), np.array([float(i), 0, 0])) for i in range(1, 4)]
    # weights 1, 2, 3: (1*1 + 2*2 + 3*3) / 6
    assert wma(poses)[0, 3] == pytest.approx(14 / 6)
    f = WMAFilter(window=2)
    for p in poses:
        out = f.update(p)
    assert out[0, 3] == pytest.approx((2 * 1 + 3 * 2) / 3)
    assert len(f) == 2


def test_rotation_mean_is_not_an_euler_mean() -> None:
    # two rotations about z at 179 and -179 deg: their mean is 180 deg, not 0
    m = mean_rotation([rot("z", 179), rot("z", -179)])
    assert np.allclose(m, rot("z", 180), atol=1e-9)
    rng = np.random.default_rng(0)
    base = rot("x", 40) @ rot("y", -70) @ rot("z", 120)
    noisy = [
        rot("x", e[0]) @ rot("y", e[1]) @ rot("z", e[2]) @ base for e in rng.normal(0, 0.5, (50, 3))
    ]
    m = mean_rotation(noisy)
    assert np.allclose(m.T @ m, np.eye(3), atol=1e-12)
    ang = np.degrees(np.arccos(np.clip((np.trace(m @ base.T) - 1) / 2, -1, 1)))
    assert ang < 0.3


def test_aggregate_drops_bad_frames_and_outliers() -> None:
    rng = np.random.default_rng(5)
    R0 = rot("z", 180) @ rot("x", 20)
    t0 = np.array([0.01, -0.02, 0.5])
    frames: list[PoseMeasurement | None] = []
    for _ in range(20):
        e = rng.normal(0, 1e-5, 3)  # 10 um
        a = rng.normal(0, 0.002, 3)  # deg
        frames.append(_meas(_T(rot("x", a[0]) @ rot("y", a[1]) @ rot("z", a[2]) @ R0, t0 + e)))
    frames[3] = None
    frames[7] = _meas(_T(R0, t0 + [0.002, 0, 0]))  # a 2 mm jump: outlier
    frames[9] = _meas(_T(rot("y", 1.0) @ R0, t0))  # a 1 deg jump: outlier
    frames[12] = _meas(_T(R0, t0), rms=3.0)  # high reprojection error
    est = aggregate(frames, max_reprojection_px=1.0)
    assert (est.n_total, est.n_missing, est.n_high_error, est.n_outliers) == (20, 1, 1, 2)
    assert est.n_frames == 16
    assert np.all(est.std_mm < 0.02) and np.all(est.std_mm > 0.003)
    assert np.all(est.std_deg < 0.004)
    assert np.max(np.abs(est.T_cw[:3, 3] - t0)) < 2e-5
    with pytest.raises(VisionError, match="usable frames"):
        aggregate([None, None, _meas(np.eye(4))])


def test_procedure_pose_both_mountings() -> None:
    R = rot("z", 30) @ rot("x", -10)
    t = np.array([0.1, -0.05, 0.6])
    T = _T(R, t)
    c, R_gp = procedure_pose(T, "camera_fixed")  # G = camera: pattern origin in the camera
    assert np.allclose(c, t) and np.allclose(R_gp, R)
    c, R_gp = procedure_pose(T, "camera_on_platform")  # G = pattern: camera origin in the pattern
    assert np.allclose(R_gp, R.T)
    assert np.allclose(R @ c + t, 0)  # the camera centre maps to the camera origin
    assert np.allclose(aggregate([_meas(T)] * 3).procedure_pose("camera_fixed")[0], t)
    with pytest.raises(VisionError, match="mounting"):
        procedure_pose(T, "camera_on_robot")


@pytest.mark.parametrize("window", [None, 7, 1])
def test_wma_of_a_window_equals_the_streaming_filter_after_its_last_update(
    window: int | None,
) -> None:
    import cv2

    from cableref.vision.filters import WMAFilter, wma

    rng = np.random.default_rng(3)
    poses = []
    for _ in range(40):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rng.normal(0, 0.3, 3))[0]
        T[:3, 3] = rng.normal(0, 0.1, 3)
        poses.append(T)
    f = WMAFilter(window or len(poses))
    for T in poses:
        streamed = f.update(T)
    np.testing.assert_array_equal(wma(poses, window), streamed)
