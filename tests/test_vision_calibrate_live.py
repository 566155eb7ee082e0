"""Live calibration (issue 14, item 1): coverage and stillness as ROS's camera_calibration judges
them, the capture loop and its stop reasons, and the whole path end to end: a rendered board
moving in front of a simulated camera, served as MJPEG on loopback, calibrated by the real
command line."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from cableref.app.calibrate_live import LiveSettings, capture_views, check_enough
from cableref.base.errors import VisionError
from cableref.camera import FolderSource, MjpegServer
from cableref.sim.calib_board import BoardSweep, station_poses
from cableref.vision import Camera, Corners, Pattern
from cableref.vision.coverage import Coverage, Stillness, view_params

PAT = Pattern.parse("chessboard:9x6:25")

#: The true camera of the end-to-end test: not the `--source sim` camera, and with a distortion
#: of its own, so that nothing can come out right by default.
TRUE = Camera(
    camera_matrix=[[650.0, 0.0, 326.0], [0.0, 652.0, 236.0], [0.0, 0.0, 1.0]],
    dist_coeffs=[-0.18, 0.06, 0.001, -0.0005, 0.0],
    image_size=(640, 480),
)


def _grid(x0: float, y0: float, dx: float, dy: float) -> Corners:
    ii, jj = np.meshgrid(np.arange(PAT.cols), np.arange(PAT.rows))
    pts = np.c_[x0 + ii.ravel() * dx, y0 + jj.ravel() * dy].astype(np.float64)
    return Corners(pts, PAT.object_points, np.arange(PAT.n_corners))


def test_view_params_follow_ros() -> None:
    # a frontal board in the middle of a 640x480 image: x = y = 0.5, no skew
    c = _grid(320 - 4 * 20, 240 - 2.5 * 20, 20, 20)
    x, y, size, skew = view_params(c, PAT, (640, 480))  # type: ignore[misc]
    assert (x, y, skew) == pytest.approx((0.5, 0.5, 0.0), abs=1e-9)
    assert size == pytest.approx(math.sqrt(160 * 100 / (640 * 480)))
    # a sheared board: the angle at the top-right outer corner is off a right angle
    sheared = Corners(c.image_points + np.c_[c.image_points[:, 1] * 0.2, 0 * c.image_points[:, 1]],
                      c.object_points, c.ids)  # fmt: skip
    assert view_params(sheared, PAT, (640, 480))[3] == pytest.approx(  # type: ignore[index]
        2 * math.atan(0.2),
        abs=1e-9,  # the right edge leans by atan(0.2)
    )
    # a partly seen board (ChArUco) has no outer corners: no parameters
    part = Corners(c.image_points[1:], c.object_points[1:], c.ids[1:])
    assert view_params(part, PAT, (640, 480)) is None


def test_coverage_is_rewarded_as_ros_does() -> None:
    cov = Coverage()
    cov.add((0.1, 0.5, 0.1, 0.0))
    assert not cov.is_new((0.15, 0.55, 0.1, 0.05))  # 0.15 from it: ROS's 0.2 says "not new"
    assert cov.is_new((0.3, 0.5, 0.1, 0.05))
    cov.add((0.8, 0.9, 0.2, 0.25))
    # x spans 0.7 of 0.7, y 0.4 of 0.7; size and skew count from 0 (small ones are not rewarded)
    assert cov.progress() == pytest.approx((1.0, 0.4 / 0.7, 0.2 / 0.4, 0.25 / 0.5))
    assert not cov.complete


def test_stillness() -> None:
    still = Stillness(frames=3, tolerance_px=0.5)
    base = _grid(100, 100, 20, 20)
    moved = Corners(base.image_points + 0.3, base.object_points, base.ids)
    assert not still.push(base) and not still.push(moved)  # two frames are not three
    assert still.push(base) and still.motion_px == pytest.approx(0.3 * math.sqrt(2))
    far = Corners(base.image_points + 2.0, base.object_points, base.ids)
    assert not still.push(far)  # 2.8 px from the frames before it
    assert not still.push(None) and not still.push(base)  # lost: the count starts again


@pytest.mark.slow
def test_capture_stops_at_coverage_with_one_view_per_pause() -> None:
    sweep = BoardSweep(PAT, hold_frames=6, move_frames=4)
    cap = capture_views(sweep, PAT, LiveSettings(min_views=10))
    assert cap.stop_reason == "coverage" and cap.state.complete
    assert len(cap.images) >= 10
    stations = [sweep.pose_at(1 + i * 10)[1] for i in range(len(sweep.poses))]
    assert len(cap.images) <= len(stations)  # never two views of one pause
    assert cap.names[0] == "view01" and cap.images[0].shape == (480, 640)


def test_capture_stops_at_views_and_saves_them(tmp_path: Path) -> None:
    cap = capture_views(BoardSweep(PAT), PAT, LiveSettings(max_views=4, save_dir=tmp_path))
    assert cap.stop_reason == "views" and len(cap.images) == 4
    saved = sorted(tmp_path.glob("view*.png"))
    assert [p.stem for p in saved] == cap.names
    assert np.array_equal(cv2.imread(str(saved[0]), cv2.IMREAD_GRAYSCALE), cap.images[0])


def test_timeout_names_what_is_short() -> None:
    ticks = iter(range(10_000))
    cap = capture_views(
        BoardSweep(PAT), PAT, LiveSettings(timeout_s=40), clock=lambda: float(next(ticks))
    )
    assert cap.stop_reason == "timeout"
    with pytest.raises(VisionError, match=r"timed out after 40 s with \d+ views .*--views N"):
        check_enough(cap, LiveSettings(timeout_s=40))


def test_folder_of_stills(tmp_path: Path) -> None:
    sweep = BoardSweep(PAT, hold_frames=1, move_frames=0, noise_std=0.0)
    for i in range(len(sweep.poses)):
        cv2.imwrite(str(tmp_path / f"f{i:02d}.png"), sweep.image(i + 1))
    with FolderSource(str(tmp_path)) as src:  # every frame another pose: never 3 still frames
        cap = capture_views(src, PAT, LiveSettings())
    assert cap.stop_reason == "end of source" and not cap.images
    with pytest.raises(VisionError, match="needs --still-frames 1"):
        check_enough(cap, LiveSettings())
    with FolderSource(str(tmp_path)) as src:
        cap = capture_views(src, PAT, LiveSettings(still_frames=1))
    assert len(cap.images) >= 10


def test_stations_fit_other_boards_and_cameras() -> None:
    for spec in ("chessboard:7x4:40", "chessboard:9x6:25"):
        poses = station_poses(TRUE, Pattern.parse(spec))
        assert len(poses) >= 15


@pytest.mark.cli
@pytest.mark.slow
def test_calibrate_live_from_mjpeg_end_to_end(tmp_path: Path) -> None:
    """The real CLI in a subprocess calibrates from an MJPEG stream of a board moving and pausing
    in front of the TRUE camera, and recovers it.

    Tolerances: fx, fy within 0.3 % and cx, cy within 2 px; the recovered distortion moves the
    rays the image sees to within 0.25 px of where the true one does inside 80 % of the image's
    radius, and 0.7 px in its far corners, which the views hardly reach (the model extrapolates
    there). Why these: 0.5 % in fx moves a board at 500 mm by about 2.4 mm in depth and the
    procedure still works, as it relies on repeatability (FIELD-NOTES); a good real calibration
    has 0.2 to 0.4 px RMS. Measured over 4 runs (about 19 views; noise 2 grey levels, JPEG 90;
    which frames the client sees varies with timing): fx, fy within 0.02 %, cx, cy within 0.7 px,
    distortion within 0.09 to 0.12 px inside and 0.27 to 0.41 px in the corners.
    """
    sweep = BoardSweep(PAT, TRUE, hold_frames=12, move_frames=6, seed=3)
    out, plot = tmp_path / "camera.yaml", tmp_path / "calib.png"
    with MjpegServer(sweep.image, fps=30.0) as server:
        r = subprocess.run(
            [sys.executable, "-m", "cableref", "calibrate", "--source", server.url,
             "--pattern", str(PAT), "-o", str(out), "--plot", str(plot), "--json",
             "--timeout", "240"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["live"]["stop_reason"] == "coverage" and d["live"]["coverage_complete"]
    assert d["format"] == "ROS camera_info YAML" and plot.exists()
    assert "view 10 taken" in r.stderr and "100 %" in r.stderr
    cam = Camera.from_file(out)
    assert cam.image_size == TRUE.image_size
    assert abs(cam.fx / TRUE.fx - 1) < 0.003 and abs(cam.fy / TRUE.fy - 1) < 0.003
    assert abs(cam.cx - TRUE.cx) < 2.0 and abs(cam.cy - TRUE.cy) < 2.0
    # the distortion: compare what the two models do to the rays that the image sees, in pixels
    # (not their coefficients: k2 and k3 trade off against each other)
    u, v = np.meshgrid(np.linspace(0, 639, 24), np.linspace(0, 479, 18))
    pix = np.c_[u.ravel(), v.ravel()].reshape(-1, 1, 2)
    rays = cv2.undistortPoints(pix, TRUE.camera_matrix, TRUE.dist_coeffs).reshape(-1, 2)
    true_d = _distort(rays, TRUE.dist_coeffs) @ np.diag([TRUE.fx, TRUE.fy])
    est_d = _distort(rays, cam.dist_coeffs) @ np.diag([TRUE.fx, TRUE.fy])
    err = np.linalg.norm(est_d - true_d, axis=1)
    # the views reach the image's edges but hardly its corners, where the model extrapolates
    radius = np.linalg.norm(pix.reshape(-1, 2) - [TRUE.cx, TRUE.cy], axis=1)
    inner = radius < 0.8 * radius.max()
    print(f"fx {cam.fx:.3f} fy {cam.fy:.3f} cx {cam.cx:.3f} cy {cam.cy:.3f} distortion: "
          f"{err[inner].max():.3f} px inside, {err.max():.3f} px in the corners")  # fmt: skip
    assert err[inner].max() < 0.25 and err.max() < 0.7
    assert d["rms_px"] < 0.2


def _distort(xy: np.ndarray, d: np.ndarray) -> np.ndarray:
    """OpenCV's plumb_bob distortion of normalised points (N, 2)."""
    k1, k2, p1, p2, k3 = d[:5]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.c_[xd, yd]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", "calibrate", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.cli
@pytest.mark.slow
def test_cli_timeout_and_usage_errors(tmp_path: Path) -> None:
    out = tmp_path / "camera.toml"
    r = _cli("--source", "sim", "--pattern", str(PAT), "-o", str(out), "--timeout", "1")
    assert r.returncode == 2, r.stderr
    text = " ".join(r.stderr.split())
    assert "timed out after 1 s" in text and "no camera file written" in text
    assert "Traceback" not in r.stderr and not out.exists()
    r = _cli("x.png", "--source", "sim", "--pattern", str(PAT))
    assert r.returncode == 2 and "either image files or --source" in r.stderr
    r = _cli("--source", "sim", "--pattern", str(PAT), "--views", "2")
    assert r.returncode == 2 and "--views: need at least 3" in r.stderr


@pytest.mark.cli
@pytest.mark.slow
def test_cli_sim_views_to_toml(tmp_path: Path) -> None:
    out = tmp_path / "camera.toml"
    r = _cli("--source", "sim", "--pattern", str(PAT), "-o", str(out), "--views", "6", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["live"]["stop_reason"] == "views" and len(d["views"]) == 6
    assert d["format"] == "camera.toml" and Camera.from_file(out).pattern == str(PAT)
