"""Tracking in the pose sensor: the last frame's corners refined in place, on rendered views.

Every tracked pose must equal a full detection's (within 0.02 mm and 0.02 deg), and a frame
where tracking would go wrong (a jump by one square, along a side or diagonally, an occluder,
the board leaving the image) must give the full detection's answer or None, never another pose.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor

CAM = Camera(
    camera_matrix=[[1000.0, 0, 639.5], [0, 1000.0, 359.5], [0, 0, 1]],
    dist_coeffs=[-0.1, 0.05, 0, 0, 0],
    image_size=(1280, 720),
)
PAT = Pattern.parse("chessboard:9x6:26.1")
CENTRE = np.array([4 * PAT.square, 2.5 * PAT.square, 0.0])


def board_pose(shift_board_m: tuple[float, float] = (0.0, 0.0), x_m: float = 0.0) -> np.ndarray:
    """T_cw of the board at 0.5 m, tilted, moved by ``shift_board_m`` along its own axes."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.radians([15.0, -10.0, 170.0]))[0]
    local = CENTRE - np.array([shift_board_m[0], shift_board_m[1], 0.0])
    T[:3, 3] = np.array([x_m, 0.0, 0.5]) - T[:3, :3] @ local
    return T


def frame(T: np.ndarray, seed: int = 0, occlude: tuple[int, int, int, int] | None = None):  # type: ignore[no-untyped-def]
    img = render(PAT, CAM, T, blur_px=0.8, noise_std=2.0, rng=np.random.default_rng(seed))
    if occlude is not None:
        x0, y0, x1, y1 = occlude
        img[y0:y1, x0:x1] = 90  # a grey occluder (a cable, a hand)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


def pose_diff(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d_mm = 1000.0 * float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    r = a[:3, :3].T @ b[:3, :3]
    d_deg = float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))
    return d_mm, d_deg


@pytest.mark.slow
def test_a_steady_stream_is_tracked_with_the_full_detections_accuracy() -> None:
    tracked, full = PoseSensor(CAM, PAT), PoseSensor(CAM, PAT, tracking=False)
    for i in range(12):
        g = frame(board_pose(x_m=0.002 * np.sin(i / 3)), seed=i)
        a, b = tracked.measure(g), full.measure(g)
        assert a is not None and b is not None
        d_mm, d_deg = pose_diff(a.T_cw, b.T_cw)
        assert d_mm < 0.02 and d_deg < 0.02
    assert tracked.tracked_frames == 11 and tracked.full_detections == 1
    assert full.tracked_frames == 0 and full.full_detections == 12


@pytest.mark.parametrize(
    "shift",
    [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)],
    ids=["+x", "+y", "-x", "diag++", "diag-+", "diag+-", "diag--"],
)
def test_a_jump_by_one_square_is_never_tracked_onto_the_neighbour(
    shift: tuple[float, float],
) -> None:
    # The board jumps by exactly one square between two frames: every predicted corner sits on
    # a neighbouring corner, which cornerSubPix would accept; the checks must refuse it.
    s = PAT.square
    sensor = PoseSensor(CAM, PAT)
    assert sensor.measure(frame(board_pose())) is not None
    T1 = board_pose((shift[0] * s, shift[1] * s))
    m = sensor.measure(frame(T1, seed=1))
    assert m is not None  # the full detection finds the board at its new place
    d_mm, d_deg = pose_diff(m.T_cw, T1)
    assert d_mm < 1.0 and d_deg < 0.2, (d_mm, d_deg)  # the true pose, not one square off
    assert sensor.tracked_frames == 0


def test_an_occluder_over_the_board_gives_none_or_the_true_pose() -> None:
    sensor = PoseSensor(CAM, PAT)
    T = board_pose()
    first = sensor.measure(frame(T))
    assert first is not None
    xs, ys = first.image_points[:, 0], first.image_points[:, 1]
    x0, x1 = int(xs.min()), int(xs.max())
    y0, y1 = int(ys.min()), int(ys.max())
    # a band over a third of the board
    m = sensor.measure(frame(T, seed=2, occlude=(x0, y0, x0 + (x1 - x0) // 3, y1)))
    if m is not None:
        d_mm, d_deg = pose_diff(m.T_cw, T)
        assert d_mm < 1.0 and d_deg < 0.2
    assert sensor.tracked_frames == 0  # not tracked through the occluder


def test_a_board_leaving_the_image_is_not_tracked() -> None:
    sensor = PoseSensor(CAM, PAT)
    assert sensor.measure(frame(board_pose())) is not None
    # sideways until part of the board is out of the image
    T = board_pose(x_m=0.3)
    pts = (T[:3, :3] @ PAT.object_points.T).T + T[:3, 3]
    u = CAM.project(pts)[:, 0]
    assert (u > 1280).any() and (u < 1280).any()
    m = sensor.measure(frame(T, seed=3))
    assert m is None
    assert sensor.tracked_frames == 0
    # back in view: detected afresh, then tracked again
    assert sensor.measure(frame(board_pose(), seed=4)) is not None
    assert sensor.measure(frame(board_pose(), seed=5)) is not None
    assert sensor.tracked_frames == 1


@pytest.mark.parametrize(("x_mm", "tracked"), [(4.0, 1), (12.0, 0)])
def test_a_fast_motion_falls_back_to_a_full_detection(x_mm: float, tracked: int) -> None:
    # the corners are about 52 px apart: 4 mm (8 px) is tracked, 12 mm (24 px, more than the
    # bound of 0.3 spacing) is detected afresh; both give the true pose
    sensor = PoseSensor(CAM, PAT)
    assert sensor.measure(frame(board_pose())) is not None
    T = board_pose(x_m=x_mm / 1000.0)
    m = sensor.measure(frame(T, seed=6))
    assert m is not None
    assert sensor.tracked_frames == tracked and sensor.full_detections == 2 - tracked
    d_mm, d_deg = pose_diff(m.T_cw, T)
    assert d_mm < 1.0 and d_deg < 0.2


def test_charuco_boards_are_detected_every_frame() -> None:
    pat = Pattern.parse("charuco:7x5:30:15:DICT_6X6_250")
    sensor = PoseSensor(CAM, pat)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.radians([10.0, -5.0, 180.0]))[0]
    T[:3, 3] = np.array([0.0, 0.0, 0.5]) - T[:3, :3] @ np.array([0.09, 0.06, 0.0])
    for seed in range(3):
        img = render(pat, CAM, T, blur_px=0.8, noise_std=2.0, rng=np.random.default_rng(seed))
        assert sensor.measure(img) is not None
    assert sensor.tracking and sensor.tracked_frames == 0 and sensor.full_detections == 3


def test_tracking_can_be_turned_off_and_reset() -> None:
    sensor = PoseSensor(CAM, PAT)
    g = frame(board_pose())
    assert sensor.measure(g) is not None and sensor.measure(g) is not None
    assert sensor.tracked_frames == 1
    sensor.reset_tracking()
    assert sensor.measure(g) is not None and sensor.full_detections == 2


def test_a_motion_beyond_the_refinement_window_is_not_tracked_in_place() -> None:
    # 14 px, more than the 11 px window and less than the motion bound: cornerSubPix started at
    # the old corners stays on edges and flat patches there, a stale grid that every other check
    # would pass (the case the R_og probe moves met)
    sensor = PoseSensor(CAM, PAT)
    assert sensor.measure(frame(board_pose())) is not None
    T = board_pose(x_m=0.007)
    m = sensor.measure(frame(T, seed=7))
    assert m is not None
    d_mm, d_deg = pose_diff(m.T_cw, T)
    assert d_mm < 1.0 and d_deg < 0.2, (d_mm, d_deg)
    assert sensor.tracked_frames == 0


def test_asymmetry_tells_corners_from_other_points() -> None:
    from cableref.vision.tracking import MAX_ASYMMETRY, asymmetry

    g = frame(board_pose())
    m = PoseSensor(CAM, PAT, tracking=False).measure(g)
    assert m is not None
    assert np.max(asymmetry(g, m.image_points, 11)) < MAX_ASYMMETRY / 10
    for off in (2.0, 5.0, 14.0):
        assert np.min(asymmetry(g, m.image_points + [off, 0.0], 11)) > MAX_ASYMMETRY
