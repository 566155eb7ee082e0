"""The printed targets beyond the classic chessboard: AprilTag grids (``apriltag-grid``), the
sector-based chessboard detector (``chessboard-sb``), the true-scale sheet (``cableref pattern
print``) and the advice per camera (``cableref pattern suggest``)."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

import cableref
from cableref.base.errors import VisionError
from cableref.sim import advice
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor, apriltag, calibrate, printing, solve_pose
from cableref.vision.pattern import SB_FLAGS

# the package this test imported (installed or the checkout), for the command in a subprocess
PACKAGE_ROOT = str(Path(cableref.__file__).resolve().parent.parent)
GRID = "apriltag-grid:4x3:50:15"
# a cheap lens with strong barrel distortion, small images
CAM = Camera(
    np.array([[620.0, 0.0, 322.0], [0.0, 620.0, 236.0], [0.0, 0.0, 1.0]]),
    np.array([-0.25, 0.1, 0.0, 0.0, 0.0]),
    (640, 480),
)


def _pose(pat: Pattern, tilt: tuple[float, float, float], dist: float) -> np.ndarray:
    R = (
        cv2.Rodrigues(np.radians([tilt[0], 0, 0]))[0]
        @ cv2.Rodrigues(np.radians([0, tilt[1], 0]))[0]
        @ cv2.Rodrigues(np.radians([0, 0, tilt[2]]))[0]
    )
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.array([0.0, 0.0, dist]) - R @ np.array([*pat.centre, 0.0])
    return T


def _truth(cam: Camera, obj: np.ndarray, T: np.ndarray) -> np.ndarray:
    rv = cv2.Rodrigues(T[:3, :3])[0]
    img, _ = cv2.projectPoints(obj, rv, T[:3, 3], cam.camera_matrix, cam.dist_coeffs)
    return np.asarray(img).reshape(-1, 2)


def _pose_error(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    d = float(np.max(np.abs(T[:3, 3] - T_true[:3, 3]))) * 1000.0
    ang = float(np.degrees(np.linalg.norm(cv2.Rodrigues(T[:3, :3] @ T_true[:3, :3].T)[0])))
    return d, ang


@pytest.fixture(scope="module")
def grid_view() -> tuple[Pattern, np.ndarray, np.ndarray]:
    pat = Pattern.parse(GRID)
    T = _pose(pat, (10.0, -6.0, 160.0), 0.5)  # upside down, tilted
    img = render(pat, CAM, T, blur_px=1.2, noise_std=1.0, rng=np.random.default_rng(1))
    return pat, T, img


def test_apriltag_grid_spec() -> None:
    p = Pattern.parse(GRID)
    assert p.kind == "apriltag-grid" and (p.cols, p.rows) == (4, 3)
    assert p.square == pytest.approx(0.05) and p.gap == pytest.approx(0.015)
    assert p.canonical_spec == "apriltag-grid:4x3:50:15:DICT_APRILTAG_36h11"
    assert Pattern.parse(p.canonical_spec) == p
    assert p.extent == pytest.approx((0.0, 0.0, 0.245, 0.18))
    assert p.n_corners == 48 and p.object_points.shape == (48, 3)
    # tag 5 (row 1, column 1): its corners clockwise from its top-left, 65 mm along each axis
    assert p.object_points[20:24, :2] == pytest.approx(
        np.array([[0.065, 0.065], [0.115, 0.065], [0.115, 0.115], [0.065, 0.115]])
    )
    assert Pattern.parse("apriltag-grid:2x1:30:10:dict_apriltag_25h9").dictionary == (
        "DICT_APRILTAG_25h9"
    )
    for bad, needle in (
        ("apriltag-grid:1x1:50:15", "at least 2 tags"),
        ("apriltag-grid:4x3:50:2", "at least one tag cell"),
        ("apriltag-grid:4x3:50:15:DICT_4X4_50", "unknown AprilTag dictionary"),
        ("apriltag-grid:30x30:50:15:DICT_APRILTAG_16h5", "has only 30"),
        ("apriltag-grid:4x3:50", "4 or 5 fields"),
    ):
        with pytest.raises(VisionError, match=needle):
            Pattern.parse(bad)


def test_chessboard_sb_spec() -> None:
    p = Pattern.parse("chessboard-sb:9x6:26.1")
    assert p.kind == "chessboard" and p.detector == "sb"
    assert p.canonical_spec == "chessboard-sb:9x6:26.1"
    assert Pattern.parse(p.canonical_spec) == p != Pattern.parse("chessboard:9x6:26.1")
    with pytest.raises(VisionError, match="half turn"):
        Pattern.parse("chessboard-sb:9x7:20")


def test_grid_corners_match_the_rendered_truth(grid_view) -> None:  # type: ignore[no-untyped-def]
    """Every tag found, in the board frame's order, each corner within a tenth of a pixel of
    where the camera model puts it, on a strongly distorted lens; the detector's own corners
    sit half a pixel off (the AprilTag convention) and are worse."""
    pat, T, img = grid_view
    c = pat.detect(img, camera=CAM)
    assert c is not None and c.n == 48
    assert list(c.ids) == list(range(48))
    err = np.linalg.norm(c.image_points - _truth(CAM, c.object_points, T), axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.1 and err.max() < 0.3
    raw = apriltag.detect_grid(pat, img, CAM, refine=False)
    assert raw is not None
    raw_err = np.linalg.norm(raw.image_points - _truth(CAM, raw.object_points, T), axis=1)
    assert np.sqrt(np.mean(raw_err**2)) > 3 * np.sqrt(np.mean(err**2))


def test_large_tags_need_the_distortion_handled() -> None:
    """Large tags on a distorted lens: their sides are curved, so sides fitted as straight lines
    in the image put the corners 0.4 px off; fitted in the distortion-free view, 0.01 px."""
    pat = Pattern.parse("apriltag-grid:2x1:100:20")
    T = _pose(pat, (10.0, -6.0, 160.0), 0.4)
    img = render(pat, CAM, T, blur_px=1.2, noise_std=1.0, rng=np.random.default_rng(1))
    rms = []
    for cam in (CAM, None):
        c = pat.detect(img, camera=cam)
        assert c is not None and c.n == 8
        e = np.linalg.norm(c.image_points - _truth(CAM, c.object_points, T), axis=1)
        rms.append(float(np.sqrt(np.mean(e**2))))
    assert rms[0] < 0.05 and rms[1] > 0.2


def test_grid_pose_and_a_partly_hidden_grid(grid_view) -> None:  # type: ignore[no-untyped-def]
    pat, T, img = grid_view
    m = PoseSensor(CAM, pat).measure(img)
    assert m is not None and m.n_corners == 48
    d, ang = _pose_error(m.T_cw, T)
    assert d < 0.3 and ang < 0.05
    assert np.all(np.isfinite(m.covariance)) and 0 < m.std_mm.max() < 0.1
    # half the tags hidden: the others still give the pose, in the same frame
    hidden = render(
        pat, CAM, T, blur_px=1.2, occlusion=0.5, rng=np.random.default_rng(2), noise_std=1.0
    )
    m2 = PoseSensor(CAM, pat).measure(hidden)
    assert m2 is not None and 8 <= m2.n_corners < 48
    d2, ang2 = _pose_error(m2.T_cw, T)
    assert d2 < 1.0 and ang2 < 0.2
    # a sheet with one tag is no pose (one tag's pose flips)
    assert PoseSensor(CAM, pat).measure(np.full((480, 640), 200, np.uint8)) is None


def test_grid_is_tracked_in_its_neighbourhood(grid_view) -> None:  # type: ignore[no-untyped-def]
    """The second frame is searched around the first one's corners and gives the same pose."""
    pat, T, img = grid_view
    s = PoseSensor(CAM, pat)
    a, b = s.measure(img), s.measure(img)
    assert a is not None and b is not None and s._last_roi is not None
    x0, y0, x1, y1 = s._last_roi
    assert (x1 - x0) * (y1 - y0) < 640 * 480
    assert np.allclose(a.T_cw, b.T_cw, atol=1e-7)


@pytest.mark.slow
def test_sb_chessboard_gives_the_classic_frame() -> None:
    """The SB detector returns the corners reversed; the pattern resolves the order, so a board
    seen upside down has the frame it has with the classic detector."""
    sb = Pattern.parse("chessboard-sb:9x6:20")
    T = _pose(sb, (8.0, -5.0, 180.0), 0.45)
    img = render(sb, CAM, T, blur_px=1.0, rng=np.random.default_rng(3))
    c = sb.detect(img)
    assert c is not None
    d, ang = _pose_error(solve_pose(CAM, c).T_cw, T)
    assert d < 0.5 and ang < 0.5  # the reversed order would be half a turn off
    raw, pts = cv2.findChessboardCornersSB(img, (9, 6), flags=SB_FLAGS)
    assert raw
    assert np.allclose(c.image_points, pts.reshape(-1, 2)[::-1], atol=1e-3)


def test_calibration_accepts_a_tag_grid() -> None:
    pat = Pattern.parse(GRID)
    rng = np.random.default_rng(4)
    views = []
    for i in range(6):
        tilt = (float(rng.uniform(-25, 25)), float(rng.uniform(-25, 25)), 30.0 * i)
        T = _pose(pat, tilt, float(rng.uniform(0.55, 0.7)))
        views.append(render(pat, CAM, T, blur_px=1.0, rng=rng))
    res = calibrate(views, pat, outlier_factor=None)
    assert res.camera.fx == pytest.approx(620.0, rel=0.01)
    assert res.rms_px < 0.3
    with pytest.raises(VisionError, match="needs a chessboard"):
        calibrate(views, pat, release_object=True)


def _svg_rects(path: Path) -> tuple[ET.Element, dict[str, list[dict[str, float]]]]:
    root = ET.parse(path).getroot()
    ns = "{http://www.w3.org/2000/svg}"
    out: dict[str, list[dict[str, float]]] = {}
    for r in root.iter(f"{ns}rect"):
        geo = {k: float(r.get(k, "0")) for k in ("x", "y", "width", "height")}
        out.setdefault(r.get("class", ""), []).append(geo)
    return root, out


@pytest.mark.parametrize(
    ("spec", "sheet"), [("chessboard:9x6:26.1", "A3"), (GRID, "A3"), ("chessboard:5x4:15", "A5")]
)
def test_svg_is_true_scale(tmp_path: Path, spec: str, sheet: str) -> None:
    pat = Pattern.parse(spec)
    out = tmp_path / "p.svg"
    printing.write(pat, out, sheet)
    root, rects = _svg_rects(out)
    w, h = root.get("width", ""), root.get("height", "")
    assert w.endswith("mm") and h.endswith("mm")
    assert root.get("viewBox") == f"0 0 {w[:-2]} {h[:-2]}"  # one user unit is a millimetre
    assert {float(w[:-2]), float(h[:-2])} == set(printing.SHEETS[sheet])
    assert sum(r["width"] for r in rects["scale-segment"]) == pytest.approx(50.0)
    assert rects["scale"][0]["width"] == pytest.approx(100.0)
    (quiet,) = rects["quiet-zone"]
    if pat.kind == "chessboard":
        sq = rects["square"]
        assert len(sq) == 35 if spec.endswith(":26.1") else len(sq) == 15
        for r in sq:
            assert r["width"] == pytest.approx(pat.square * 1000) == r["height"]
        xs = [r["x"] for r in sq] + [r["x"] + r["width"] for r in sq]
    else:
        cells = rects["cell"]
        for r in cells:
            assert r["width"] == pytest.approx(50.0 / 8) == r["height"]
        xs = [r["x"] for r in cells] + [r["x"] + r["width"] for r in cells]
        ys = [r["y"] for r in cells] + [r["y"] + r["height"] for r in cells]
        assert max(ys) - min(ys) == pytest.approx(180.0)  # 3 tags of 50 and 2 gaps of 15
    x0, _y0, x1, _y1 = pat.extent
    assert max(xs) - min(xs) == pytest.approx((x1 - x0) * 1000)
    margin = pat.quiet_zone * 1000
    assert quiet["width"] == pytest.approx((x1 - x0) * 1000 + 2 * margin)
    assert min(xs) - quiet["x"] == pytest.approx(margin)
    assert pat.canonical_spec in out.read_text()


def test_print_refuses_what_does_not_fit_or_print(tmp_path: Path) -> None:
    with pytest.raises(VisionError, match="needs 323 x 257 mm.*A4"):
        printing.write(Pattern.parse("chessboard:9x6:26.1"), tmp_path / "a.svg")
    with pytest.raises(VisionError, match="no printed pattern"):
        printing.write(Pattern.parse("scene"), tmp_path / "a.svg")
    with pytest.raises(VisionError, match=r"\.svg or \.pdf"):
        printing.write(Pattern.parse(GRID), tmp_path / "a.png", "A3")
    with pytest.raises(VisionError, match="--sheet"):
        printing.parse_sheet("B7")


@pytest.mark.slow
def test_advice_refuses_what_the_camera_cannot_resolve() -> None:
    """The README's ChArUco board with the paper's 640 x 480 camera at 500 mm: not found, so
    refused; the tag grid of the same sheet is found in every frame."""
    from cableref.sim.camera_presets import PAPER_SIM, preset_camera

    cam = preset_camera("paper")
    assert cam is not None
    look = {k: PAPER_SIM[k] for k in ("noise_std", "blur_px", "jpeg_quality")}
    bad = advice.measure(cam, "charuco:10x7:26.1:19:DICT_5X5_100", 0.5, frames=4, **look)
    assert bad.refused is not None and "rendered frames" in bad.refused
    good = advice.measure(cam, GRID, 0.5, frames=4, **look)
    assert good.refused is None and good.found == good.frames == 8
    assert 0 < good.sigma_deg < 0.05
    assert advice.best([bad, good]) is good
    tiny = advice.measure(cam, "chessboard:9x6:1", 2.0, frames=4)
    assert tiny.refused is not None and "px" in tiny.refused and tiny.frames == 0
    specs = advice.candidates(cam, 0.5, "A4")
    assert [Pattern.parse(s).kind for s in specs] == [
        "chessboard",
        "chessboard",
        "apriltag-grid",
        "charuco",
    ]
    for s in specs:  # each fits the sheet it was sized for
        printing.layout(Pattern.parse(s), "A4")


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    path = os.pathsep.join(p for p in (PACKAGE_ROOT, os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, "COLUMNS": "200", "PYTHONPATH": path}
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.cli
@pytest.mark.slow
def test_pattern_commands(tmp_path: Path) -> None:
    r = _cli("pattern", "print", GRID, "-o", "g.pdf", "--sheet", "A3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "g.pdf").read_bytes().startswith(b"%PDF")
    r = _cli("pattern", "print", "chessboard:9x6:26.1", "-o", "c.svg", cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and "A4" in r.stderr
    r = _cli(
        "pattern",
        "suggest",
        "--camera-preset",
        "paper",
        "--distance-m",
        "0.5",
        "--pattern",
        "charuco:10x7:26.1:19:DICT_5X5_100",
        "--frames",
        "3",
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot resolve" in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["homing", "facade"])
def test_demo_centres_another_board_where_the_cells_was(scenario: str) -> None:
    """``demo --pattern``: a tag grid (origin at a corner) is put with its centre where the
    cell's chessboard (origin at its first inner corner) had its centre, in the base frame."""
    from cableref.app.cell import default_cell, load_cell
    from cableref.app.demo import _with_pattern
    from cableref.base.clock import VirtualClock
    from cableref.sim.cell import SimCell

    cfg = load_cell(default_cell(scenario))
    new = _with_pattern(cfg, Pattern.parse(GRID))
    pose = np.r_[cfg.sim.target_position_m, np.radians(cfg.sim.target_orientation_deg)]
    centres = []
    for c in (cfg, new):
        T = SimCell(c, VirtualClock()).T_cw_true(pose)
        centres.append(T[:3, :3] @ np.array([*c.pattern.centre, 0.0]) + T[:3, 3])
    assert np.allclose(centres[0], centres[1], atol=1e-9)
    assert _with_pattern(cfg, Pattern.parse("scene")).sim == cfg.sim
