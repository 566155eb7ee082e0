"""Calibration on OpenCV's own views and on rendered views; camera files."""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np
import pytest

from _vision_common import CHARUCO, CHESS, board_pose
from cableref.base.errors import VisionError
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor, calibrate, load_gray

LEFT = sorted(glob.glob(str(CHESS / "left*.jpg")))


@pytest.fixture(scope="module")
def published() -> Camera:
    return Camera.from_file(CHESS / "left_intrinsics.yml")


def test_reads_opencv_filestorage(published: Camera) -> None:
    assert published.image_size == (640, 480)
    assert published.fx == pytest.approx(535.9157, abs=1e-3)
    assert published.cy == pytest.approx(235.5708, abs=1e-3)
    assert published.dist_coeffs.shape == (5,)
    assert published.dist_coeffs[0] == pytest.approx(-0.26637, abs=1e-5)
    assert published.rms_px == pytest.approx(0.3926, abs=1e-4)
    assert published.pattern == "chessboard:9x6:25"


def test_tutorial_settings_reproduce_the_published_calibration(published: Camera) -> None:
    assert len(LEFT) == 13
    r = calibrate(
        LEFT, "chessboard:9x6:25", fix_aspect_ratio=True, subpix_window=11, outlier_factor=None
    )
    assert len(r.used) == 13 and not r.missing and not r.outliers
    assert abs(r.camera.fx / published.fx - 1) < 0.005
    assert r.camera.fx == pytest.approx(r.camera.fy)
    assert r.rms_px < 0.45
    assert abs(r.camera.cx - published.cx) < 3 and abs(r.camera.cy - published.cy) < 3


def test_outlier_views_are_left_out_and_named(tmp_path: Path, published: Camera) -> None:
    blank = tmp_path / "blank.png"
    import cv2

    cv2.imwrite(str(blank), np.full((480, 640), 200, np.uint8))
    plot = tmp_path / "errors.png"
    r = calibrate([*LEFT, str(blank)], "chessboard:9x6:25", fix_aspect_ratio=True, plot=plot)
    assert r.missing == ["blank.png"]
    assert list(r.outliers) == ["left02.jpg"]  # 1.2 px against a median of 0.19 px
    assert "left02.jpg" not in r.used and len(r.used) == 12
    assert r.rms_px < 0.3 and abs(r.camera.fx / published.fx - 1) < 0.01
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = tmp_path / "camera.toml"
    r.camera.to_toml(out)
    back = Camera.from_file(out)
    assert np.allclose(back.camera_matrix, r.camera.camera_matrix, rtol=0, atol=0)
    assert np.allclose(back.dist_coeffs, r.camera.dist_coeffs, rtol=0, atol=0)
    assert back.image_size == (640, 480) and back.rms_px == r.rms_px
    assert back.per_view_rms_px == r.camera.per_view_rms_px
    assert back.pattern == "chessboard:9x6:25"
    assert not list(tmp_path.glob(".camera.toml.*"))  # no temporary file left behind


def test_calibration_errors(tmp_path: Path) -> None:
    with pytest.raises(VisionError, match="no images"):
        calibrate([], "chessboard:9x6:25")
    with pytest.raises(VisionError, match="found in 0 of 1"):
        calibrate([np.full((480, 640), 90, np.uint8)], "chessboard:9x6:25")
    with pytest.raises(VisionError, match="all views must come from the same camera"):
        calibrate([LEFT[0], np.zeros((100, 100), np.uint8)], "chessboard:9x6:25")


def test_calibration_recovers_a_rendered_camera() -> None:
    """Views rendered with a known distorted camera: calibration gets the camera back."""
    true = Camera(
        camera_matrix=[[700.0, 0, 322.0], [0, 700.0, 236.0], [0, 0, 1]],
        dist_coeffs=[-0.2, 0.08, 0.0, 0.0, 0.0],
        image_size=(640, 480),
    )
    pat = Pattern.parse("chessboard:9x6:20")
    centre = np.array([4 * pat.square, 2.5 * pat.square, 0.0])
    rng = np.random.default_rng(7)
    views = []
    for tx, ty, roll, dx, dy in [
        (25, 0, 0, 0.0, 0.0),
        (-25, 0, 90, 0.04, 0.0),
        (0, 25, 180, -0.04, 0.02),
        (0, -25, 10, 0.04, -0.02),
        (15, 15, -80, -0.03, 0.0),
        (-15, 20, 30, 0.0, 0.03),
    ]:
        T = board_pose(tx, ty, roll, 0.38, centre)
        T[:3, 3] += [dx, dy, 0]
        views.append(render(pat, true, T, blur_px=0.6, noise_std=1.0, rng=rng))
    r = calibrate(views, pat, subpix_window=None)
    assert len(r.used) == 6, (r.missing, r.outliers)
    assert abs(r.camera.fx / true.fx - 1) < 0.005
    assert abs(r.camera.cx - true.cx) < 2 and abs(r.camera.cy - true.cy) < 2
    assert abs(r.camera.dist_coeffs[0] - (-0.2)) < 0.03
    assert r.rms_px < 0.2


def test_charuco_sample_pose() -> None:
    """OpenCV's ChArUco tutorial image: 24 corners, the board where OpenCV puts it."""
    cam = Camera.from_file(CHARUCO / "tutorial_camera_charuco.yml")
    pat = Pattern.parse("charuco:5x7:40:20:DICT_6X6_250")
    gray = load_gray(CHARUCO / "choriginal.jpg")
    for method in ("iterative", "ippe"):
        m = PoseSensor(cam, pat, method=method).measure(gray)  # type: ignore[arg-type]
        assert m is not None and m.n_corners == 24
        # OpenCV's ChArUco frame has its origin at the board's outer corner, which is (-s, -s)
        # in cableref's board frame (origin at the first inner corner)
        outer = (m.T_cw @ [-pat.square, -pat.square, 0.0, 1.0])[:3] * 1000.0
        assert np.all(np.abs(outer - [-91.2, -189.1, 398.7]) < 1.0), outer
        assert m.reprojection_rms_px < 0.5
        assert np.all(m.std_mm < 0.5)


def test_charuco_render_roundtrip() -> None:
    cam = Camera(
        camera_matrix=[[900.0, 0, 639.5], [0, 900.0, 359.5], [0, 0, 1]],
        dist_coeffs=[0.0] * 5,
        image_size=(1280, 720),
    )
    pat = Pattern.parse("charuco:5x7:40:20:DICT_6X6_250")
    T = board_pose(15, -10, 180, 0.55, np.array([1.5 * pat.square, 2.5 * pat.square, 0.0]))
    m = PoseSensor(cam, pat).measure(render(pat, cam, T, blur_px=0.6))
    assert m is not None and m.n_corners == 24
    assert np.max(np.abs(m.T_cw[:3, 3] - T[:3, 3])) < 0.2e-3
