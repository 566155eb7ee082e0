"""The scene sensor on real photograph pairs of planar scenes with published ground-truth
homographies (``tests/data/planar/``, see its README), beside plain OpenCV in the same test.

Within the sensor's operating range (docs/DESIGN.md, the scene sensor): the match's homography
within 1.25x plain OpenCV's error (ORB + Lowe's ratio + USAC_MAGSAC in pixels) and within 1.5 px
mean over the part of image A that lands in image B; the whole pose chain (``measure()``: the
match, the decomposition, the corners tracked and the pose fitted) within 1.5x the match's error.
Outside it, a refusal by name ("pattern lost: ..." with the reason), never a pose."""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from cableref.base.errors import VisionError
from cableref.vision import Pattern, SceneSensor
from cableref.vision.homography import decompose_homography
from cableref.vision.scene import build_reference, match_pair, pinhole_camera

PLANAR = Path(__file__).resolve().parent / "data" / "planar"

#: Pairs within the operating range: viewpoint (graf 1 to 3, Oxford: about 30 deg; adam, boston:
#: strong perspective), scale and rotation (boat: 2.3x zoom out and a turn), half the view shared
#: (boston), blur (Oxford bikes 1 to 3 and 1 to 6: defocus), light (Oxford leuven 1 to 4 and
#: 1 to 6: exposure down 4 and 6 stops or so), another sensor (city).
IN_RANGE = ["graf", "boat", "boston", "adam", "city", "bikes3", "bikes6", "leuven4", "leuven6"]
#: Outside it, with the reason the sensor gives: a 6x zoom, viewpoints of about 50 and 70 deg
#: (Oxford graf 1 to 4, 1 to 6), views sharing 24 and 40 % of the reference (homogr's BruggeTower,
#: Brussels).
OUT_OF_RANGE = [
    ("extremezoom", "orb", "matches agree on one plane"),
    ("graf4", "orb", "matches agree on one plane"),
    ("graf6", "orb", "distinctive matches"),
    ("graf6", "sift", "matches agree on one plane"),
    ("bruggetower", "orb", "of the reference view"),
    ("bruggetower", "sift", "of the reference view"),
    ("brussels", "orb", "of the reference view"),
    ("brussels", "sift", "of the reference view"),
]


@cache
def _pair(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Images A and B and the truth (A to B, px) of a pair; the views of one sequence share A
    (``bikes_a.jpg`` for ``bikes3``, ``bikes6``)."""
    path_a = PLANAR / f"{name}_a.jpg"
    if not path_a.exists():
        path_a = PLANAR / f"{name.rstrip('0123456789')}_a.jpg"
    a = cv2.imread(str(path_a), cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(str(PLANAR / f"{name}_b.jpg"), cv2.IMREAD_GRAYSCALE)
    assert a is not None and b is not None
    return a, b, np.loadtxt(PLANAR / f"{name}_H.txt")


def _apply(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = np.c_[p, np.ones(len(p))] @ H.T
    return q[:, :2] / q[:, 2:3]


def transfer_error_px(H: np.ndarray, H_true: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance between where ``H`` and the truth put the pixels of ``a`` (a grid, every
    4 px) that the truth puts inside ``b``."""
    h, w = a.shape
    ys, xs = np.mgrid[0:h:4, 0:w:4]
    p = np.c_[xs.ravel(), ys.ravel()].astype(np.float64)
    q = _apply(H_true, p)
    inside = (q[:, 0] >= 0) & (q[:, 0] < b.shape[1]) & (q[:, 1] >= 0) & (q[:, 1] < b.shape[0])
    assert inside.mean() > 0.3
    return float(np.linalg.norm(_apply(H, p[inside]) - q[inside], axis=1).mean())


def plain_opencv(a: np.ndarray, b: np.ndarray, features: str = "orb") -> np.ndarray:
    """ORB (or SIFT), Lowe's ratio 0.8, USAC_MAGSAC at 2.5 px, all in pixels: OpenCV as its
    tutorials use it, with the sensor's number of features."""
    if features == "sift":
        det = cv2.SIFT_create(nfeatures=1500)  # type: ignore[attr-defined]
    else:
        det = cv2.ORB_create(nfeatures=1500)  # type: ignore[attr-defined]
    k1, d1 = det.detectAndCompute(a, None)
    k2, d2 = det.detectAndCompute(b, None)
    norm = cv2.NORM_L2 if features == "sift" else cv2.NORM_HAMMING
    knn = cv2.BFMatcher(norm).knnMatch(d1, d2, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    p1 = np.float64([k1[m.queryIdx].pt for m in good])
    p2 = np.float64([k2[m.trainIdx].pt for m in good])
    H, _ = cv2.findHomography(p1, p2, cv2.USAC_MAGSAC, 2.5, maxIters=2000, confidence=0.999)
    assert H is not None
    return np.asarray(H / H[2, 2])


@cache
def _plain_error(name: str, features: str) -> float:
    a, b, H_true = _pair(name)
    return transfer_error_px(plain_opencv(a, b, features), H_true, a, b)


def pose_chain(a: np.ndarray, b: np.ndarray, features: str) -> tuple[np.ndarray, float]:
    """The homography (px, A to B) that the scene sensor's pose of B implies, and the pose fit's
    reprojection RMS (px): the reference view built from A (as recording a target builds it),
    the plane's normal from the two views (the decomposition of the match), then ``measure()``
    afresh: match, decomposition, corners tracked, pose fitted. The plane's distance is 1 (a
    pair of photographs has no metric scale; the homography does not depend on it)."""
    cam = pinhole_camera(a.shape[1], a.shape[0])
    ref = build_reference(cam, a, features)  # type: ignore[arg-type]
    sensor = SceneSensor(cam, Pattern.parse(f"scene:{features}"), ref, tracking=False)
    mt = sensor.match(b)
    assert mt is not None, sensor.last_reason
    ref = ref.with_plane(decompose_homography(mt.H, mt.m1).normal, 1.0)
    sensor.use(ref)
    pm = sensor.measure(b)
    assert pm is not None, sensor.last_reason
    T = pm.T_cw @ np.linalg.inv(ref.T_cs)  # reference camera to camera B
    H_n = T[:3, :3] + np.outer(T[:3, 3], ref.normal) / ref.distance
    K = cam.camera_matrix
    H = K @ H_n @ np.linalg.inv(K)
    return H / H[2, 2], pm.reprojection_rms_px


@pytest.mark.parametrize("features", ["orb", "sift"])
@pytest.mark.parametrize("name", IN_RANGE)
def test_the_match_and_the_pose_are_as_good_as_plain_opencv_on_a_real_pair(
    name: str, features: str
) -> None:
    a, b, H_true = _pair(name)
    result = match_pair(pinhole_camera(a.shape[1], a.shape[0]), a, b, features)  # type: ignore[arg-type]
    sensor = transfer_error_px(result.H, H_true, a, b)
    plain = _plain_error(name, features)  # plain OpenCV with the same features
    assert sensor <= 1.5, (name, sensor, plain)
    assert sensor <= 1.25 * plain, (name, sensor, plain)
    assert result.n_inliers >= 0.5 * result.n_matches
    assert result.reprojection_px < 2.0
    H_pose, rms = pose_chain(a, b, features)
    chain = transfer_error_px(H_pose, H_true, a, b)
    assert chain <= 1.5 * sensor, (name, chain, sensor)
    assert rms < 2.0, (name, rms)


def test_a_calibrated_camera_gives_the_same_pixels() -> None:
    """With a camera (any intrinsics without distortion) the homography in pixels is the same:
    the normalised fit is only a change of coordinates."""
    from cableref.vision import Camera

    a, b, H_true = _pair("boat")
    k = np.array([[900.0, 0.0, 300.0], [0.0, 900.0, 270.0], [0.0, 0.0, 1.0]])
    cam = Camera(k, np.zeros(5), (a.shape[1], a.shape[0]))
    r1 = match_pair(cam, a, b, "orb")
    r2 = match_pair(pinhole_camera(a.shape[1], a.shape[0]), a, b, "orb")
    assert transfer_error_px(r1.H, r2.H, a, b) < 0.5
    assert transfer_error_px(r1.H, H_true, a, b) < 1.5


@pytest.mark.parametrize(("name", "features", "reason"), OUT_OF_RANGE)
def test_a_pair_outside_the_range_is_refused_by_name(name: str, features: str, reason: str) -> None:
    a, b, _ = _pair(name)
    cam = pinhole_camera(a.shape[1], a.shape[0])
    with pytest.raises(VisionError, match=rf"^pattern lost: .*{reason}"):
        match_pair(cam, a, b, features)  # type: ignore[arg-type]
    # the whole chain: no pose, the same reason
    sensor = SceneSensor(cam, Pattern.parse(f"scene:{features}"), build_reference(cam, a, features))  # type: ignore[arg-type]
    assert sensor.measure(b) is None
    assert sensor.last_reason is not None and reason in sensor.last_reason


@pytest.mark.parametrize(("name", "within_px"), [("extremezoom", 1.0), ("graf4", 1.5)])
def test_sift_reaches_further_and_is_right_there(name: str, within_px: float) -> None:
    """SIFT matches the 6x zoom and the 50 deg viewpoint that ORB refuses, and its homography is
    right there (never a wrong one)."""
    a, b, H_true = _pair(name)
    result = match_pair(pinhole_camera(a.shape[1], a.shape[0]), a, b, "sift")
    assert transfer_error_px(result.H, H_true, a, b) < within_px


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


@pytest.mark.cli
def test_the_homography_command_on_a_real_pair(tmp_path: Path) -> None:
    a, b, H_true = _pair("graf")
    p = _cli(
        "vision", "homography", str(PLANAR / "graf_a.jpg"), str(PLANAR / "graf_b.jpg"), "--json",
        cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert set(out) == {"H", "matches", "inliers", "reprojection_px"}
    H = np.array(out["H"])
    assert H.shape == (3, 3) and out["inliers"] <= out["matches"]
    assert transfer_error_px(H, H_true, a, b) < 1.5
    # the same result as the function (one code path)
    same = match_pair(pinhole_camera(a.shape[1], a.shape[0]), a, b, "orb")
    assert np.allclose(H, same.H) and out["inliers"] == same.n_inliers


@pytest.mark.cli
def test_the_homography_command_refuses_in_one_line(tmp_path: Path) -> None:
    p = _cli(
        "vision", "homography", str(PLANAR / "extremezoom_a.jpg"),
        str(PLANAR / "extremezoom_b.jpg"), "--json",
        cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 2
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "pattern lost: only" in lines[0], p.stderr
    # images of two sizes: one line naming them
    p = _cli(
        "vision", "homography", str(PLANAR / "graf_a.jpg"), str(PLANAR / "city_b.jpg"),
        cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "city_b.jpg" in p.stderr
    p = _cli("vision", "homography", "a.png", "b.png", "--features", "surf", cwd=tmp_path)
    assert p.returncode == 2 and "--features" in p.stderr
