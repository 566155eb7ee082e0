"""Pattern specs, the board frame and bad inputs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from _vision_common import CHESS, board_pose, pose_error
from cableref.base.errors import CablerefError, ConfigError, VisionError
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor, load_gray
from cableref.vision.pattern import orient_grid


def test_parse_chessboard_and_charuco() -> None:
    p = Pattern.parse("chessboard:9x6:26.1")
    assert (p.kind, p.cols, p.rows, p.n_corners, p.squares) == ("chessboard", 9, 6, 54, (10, 7))
    assert p.square == pytest.approx(0.0261)
    assert np.allclose(p.object_points[10], [0.0261, 0.0261, 0.0])  # corner (1, 1)
    c = Pattern.parse("charuco:5x7:40:20:DICT_6X6_250")
    assert (c.kind, c.cols, c.rows, c.n_corners, c.squares) == ("charuco", 4, 6, 24, (5, 7))
    assert (c.square, c.marker, c.dictionary) == (
        pytest.approx(0.04),
        pytest.approx(0.02),
        "DICT_6X6_250",
    )
    assert Pattern.parse(c.canonical_spec) == c


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("chesboard:9x6:26.1", "unknown pattern type"),
        ("chessboard:9x6", "3 fields"),
        ("chessboard:9by6:26.1", "NxM"),
        ("chessboard:9x6:abc", "not a number"),
        ("chessboard:9x6:-3", "positive"),
        ("chessboard:8x6:25", "ambiguous"),
        ("charuco:5x7:40:20:DICT_6X6_25", "unknown ArUco dictionary"),
        ("charuco:5x7:20:40:DICT_6X6_250", "smaller than the square"),
        ("", "empty"),
    ],
)
def test_pattern_typos_are_clear_errors(spec: str, words: str) -> None:
    with pytest.raises(VisionError, match=words) as exc:
        Pattern.parse(spec)
    assert isinstance(exc.value, CablerefError) and isinstance(exc.value, ValueError)
    if spec:
        assert spec in str(exc.value)


@pytest.fixture(scope="module")
def small_camera() -> Camera:
    return Camera(
        camera_matrix=[[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]],
        dist_coeffs=[0, 0, 0, 0, 0],
        image_size=(640, 480),
    )


def test_upside_down_board_gives_the_same_physical_frame(small_camera: Camera) -> None:
    """Turn the image by a half turn: the board (and its frame) turns with it, so the pose must be
    the old one turned about the optical axis, not the old one with the corners renumbered."""
    pat = Pattern.parse("chessboard:9x6:26.1")
    centre = np.array([4 * pat.square, 2.5 * pat.square, 0.0])
    T = board_pose(10, -15, 5, 0.45, centre)
    img = render(pat, small_camera, T, blur_px=0.6)
    flipped = cv2.rotate(img, cv2.ROTATE_180)
    # principal point at the image centre and no distortion: the half turn is exact
    T_flip = np.diag([-1.0, -1.0, 1.0, 1.0]) @ T
    # the raw OpenCV orders disagree between the detectors (and may flip with the view), so
    # the same physical frame below is the colour rule's doing
    classic = cv2.findChessboardCorners(img, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH)[1]
    sb = cv2.findChessboardCornersSB(img, (9, 6))[1]
    assert np.linalg.norm(classic.reshape(-1, 2)[0] - sb.reshape(-1, 2)[0]) > 100.0
    reversed_grid = classic.reshape(6, 9, 2)[::-1, ::-1].astype(np.float64)
    fixed = orient_grid(img, reversed_grid)
    assert fixed is not None and np.allclose(fixed, classic.reshape(6, 9, 2))
    for detector in ("classic", "sb"):
        sensor = PoseSensor(small_camera, pat, detector=detector)  # type: ignore[arg-type]
        m0, m1 = sensor.measure(img), sensor.measure(flipped)
        assert m0 is not None and m1 is not None
        for m, truth in ((m0, T), (m1, T_flip)):
            dt, ang = pose_error(m.T_cw, truth)
            assert dt < 0.2 and ang < 0.1, (detector, dt, ang)


def test_black_square_at_origin(small_camera: Camera) -> None:
    pat = Pattern.parse("chessboard:9x6:26.1")
    T = board_pose(0, 0, 180, 0.5, np.array([4 * pat.square, 2.5 * pat.square, 0.0]))
    img = render(pat, small_camera, T)
    m = PoseSensor(small_camera, pat).measure(img)
    assert m is not None
    inside = small_camera.project((m.T_cw @ [-0.5 * pat.square, -0.5 * pat.square, 0, 1])[:3])
    outside = small_camera.project((m.T_cw @ [-0.5 * pat.square, 0.5 * pat.square, 0, 1])[:3])
    u, v = np.rint(inside[0]).astype(int)
    assert img[v, u] < 80  # square spanning [-s, 0] x [-s, 0] is black
    u, v = np.rint(outside[0]).astype(int)
    assert img[v, u] > 180
    assert m.T_cw[2, 2] > 0  # z = x cross y points away from the camera


def test_bad_images_are_clear_errors(small_camera: Camera, tmp_path) -> None:  # type: ignore[no-untyped-def]
    sensor = PoseSensor(small_camera, "chessboard:9x6:26.1")
    with pytest.raises(VisionError, match="empty"):
        sensor.measure(np.zeros((0, 0), np.uint8))
    with pytest.raises(VisionError, match=r"1280x720 px but the camera was calibrated at 640x480"):
        sensor.measure(np.zeros((720, 1280), np.uint8))
    with pytest.raises(VisionError, match="uint8"):
        sensor.measure(np.zeros((480, 640), np.float32))
    assert sensor.measure(np.full((480, 640), 128, np.uint8)) is None  # no pattern: None
    text = tmp_path / "notes.jpg"
    text.write_text("not a picture")
    with pytest.raises(VisionError, match="not an image"):
        load_gray(text)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(VisionError, match="empty"):
        load_gray(empty)
    with pytest.raises(VisionError, match="no such image file"):
        load_gray(tmp_path / "missing.png")
    with pytest.raises(ConfigError, match="no such camera file"):
        Camera.from_file(tmp_path / "camera.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("camera_matrix = [[1, 0, 0], [0, 1, 0]]\nimage_size = [640, 480]\n")
    with pytest.raises(ConfigError, match="camera_matrix"):
        Camera.from_file(bad)
    assert load_gray(CHESS / "left01.jpg").shape == (480, 640)
