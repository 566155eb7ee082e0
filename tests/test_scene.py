"""The scene sensor (pattern ``scene``): homography decomposition, scale from the probe move,
refusals (a repeated texture, another place), and record and reference on the simulated cell."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from _procedure_common import FACADE, HOMING, fast_cfg, record, reference
from _vision_common import board_pose, pose_error, rot
from cableref.app.cell import load_cell
from cableref.app.runtime import default_perturbation, open_cell, perturb
from cableref.app.workflow import referencing_run
from cableref.base.errors import InputError, ProcedureError, VisionError
from cableref.procedure.measure import measure_window
from cableref.sim.cell import pose_difference
from cableref.sim.render import render_texture
from cableref.sim.texture import PlaneTexture, natural_texture, scene_texture
from cableref.ui import LiveView, ghost_points
from cableref.vision import Camera, Pattern, SceneReference, SceneSensor, make_sensor
from cableref.vision.homography import decompose_homography, distance_from_probe, scene_frame
from cableref.vision.scene import build_reference

CENTRE = np.array([0.1, 0.065, 0.0])  # where the cells' cameras look on the scene's plane


def _camera() -> Camera:
    k = np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 360.0], [0.0, 0.0, 1.0]])
    return Camera(k, np.array([-0.08, 0.02, 0.0, 0.0, 0.0]), (1280, 720))


def _homography(R: np.ndarray, t: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    return R + np.outer(t, n) / d


def _rays(n: np.ndarray, count: int = 200, seed: int = 0) -> np.ndarray:
    """Normalised image coordinates of reference points on a plane of normal ``n`` in view."""
    m = np.random.default_rng(seed).uniform(-0.5, 0.5, (count, 2))
    assert np.all(np.c_[m, np.ones(count)] @ n > 0)
    return m


def _unit(v: list[float]) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a)


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(R)[0])))


# ---- decomposition ----------------------------------------------------------------------------


CASES = {
    # a plane seen obliquely, lateral motion with a rotation
    "oblique": (_unit([0.2, -0.3, 1.0]), rot("y", 4.0) @ rot("x", -2.0), [0.05, 0.01, 0.02]),
    # a plane faced squarely, moving sideways
    "fronto_lateral": (_unit([0.0, 0.0, 1.0]), rot("z", 1.0), [0.03, -0.02, 0.0]),
    # near fronto-parallel, moving mostly along the optical axis: the two valid solutions are
    # nearly alike (the wrong one's normal lies along t, a few degrees off the true one)
    "near_fronto_axial": (_unit([0.0, 0.02, 1.0]), rot("x", 0.5), [0.002, 0.0, 0.03]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_decomposition_picks_the_solution_of_the_known_plane(case: str) -> None:
    n, R, t = CASES[case]
    t = np.asarray(t)
    d = 0.4
    H = _homography(R, t, n, d)
    m1 = _rays(n)
    # findHomography returns H at any scale and sign
    dec = decompose_homography(-2.7 * H, m1, normal=n)
    assert _angle_deg(dec.R @ R.T) < 1e-6
    assert np.allclose(dec.t_over_d, t / d, atol=1e-9)
    assert np.degrees(np.arccos(min(1.0, float(dec.normal @ n)))) < 1e-6
    # the other valid solution is another motion: the choice mattered
    Hn = H / np.linalg.svd(H, compute_uv=False)[1]
    _, Rs, ts, ns = cv2.decomposeHomographyMat(Hn, np.eye(3))
    rays = np.c_[m1, np.ones(len(m1))]
    valid = [i for i in range(len(ns)) if np.all(rays @ ns[i].reshape(3) > 0)]
    assert dec.n_valid == len(valid)
    # sideways before a plane faced squarely, the other solution's plane is edge-on (the points
    # would straddle its horizon): the points alone decide; otherwise the normal must
    assert len(valid) == (1 if case == "fronto_lateral" else 2)
    far = [np.linalg.norm(ts[i].reshape(3) - t / d) + _angle_deg(Rs[i] @ R.T) for i in valid]
    if len(valid) == 2:
        assert max(far) > 1e-4


def test_near_fronto_parallel_ambiguity_is_resolved_by_continuity() -> None:
    n, R, t = CASES["near_fronto_axial"]
    t = np.asarray(t)
    H = _homography(R, t, n, 0.4)
    m1 = _rays(n)
    free = decompose_homography(H, m1)  # no prior: the two solutions score alike
    with_prior = decompose_homography(H, m1, normal=n)
    assert with_prior.margin < np.radians(10.0)  # an ambiguous case indeed
    assert free.n_valid == 2
    # the last pose (continuity) alone picks the right one
    dec = decompose_homography(H, m1, R_prior=R @ rot("y", 0.05), t_prior=t / 0.4)
    assert _angle_deg(dec.R @ R.T) < 1e-6 and np.allclose(dec.t_over_d, t / 0.4, atol=1e-9)


def test_pure_rotation_gives_no_translation() -> None:
    R = rot("y", 2.0) @ rot("z", -1.0)
    dec = decompose_homography(R, _rays(np.array([0.0, 0.0, 1.0])), normal=np.array([0, 0, 1.0]))
    assert _angle_deg(dec.R @ R.T) < 1e-6
    assert np.linalg.norm(dec.t_over_d) < 1e-9


def test_no_valid_solution_is_refused() -> None:
    # points on both sides of the plane's horizon: no plane puts them all in front
    n = _unit([2.0, 0.0, 1.0])
    rng = np.random.default_rng(3)
    m1 = np.c_[rng.uniform(-1.5, 0.5, 100), rng.uniform(-0.3, 0.3, 100)]
    H = _homography(np.eye(3), np.array([0.05, 0.0, 0.0]), n, 0.4)
    with pytest.raises(VisionError, match="no physically valid"):
        decompose_homography(H, m1, normal=n)


# ---- scale from the probe move -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "t_dir"),
    [
        (_unit([0.0, 0.0, 1.0]), _unit([1.0, 0.0, 0.0])),
        (_unit([0.14, 0.09, 1.0]), _unit([1, 1, 0.3])),
    ],
)
def test_distance_from_a_synthetic_probe(n: np.ndarray, t_dir: np.ndarray) -> None:
    d, L = 0.47, 0.02
    H = _homography(np.eye(3), L * t_dir, n, d)
    dist, normal, dec = distance_from_probe(3.0 * H, _rays(n), L)
    assert dist == pytest.approx(d, rel=1e-9)
    assert np.allclose(normal, n, atol=1e-9)
    with pytest.raises(VisionError, match="did not change"):
        distance_from_probe(np.eye(3), _rays(n), L)


def _render(T: np.ndarray, seed: int, texture: PlaneTexture | None = None) -> np.ndarray:
    return render_texture(
        texture or scene_texture(0),
        _camera(),
        T,
        blur_px=1.5,
        noise_std=1.5,
        jpeg_quality=85,
        rng=np.random.default_rng(seed),
    )


def _moved(T: np.ndarray, dt: list[float], deg: list[float]) -> np.ndarray:
    """T_cw after the camera moved: rotated by ``deg`` (xyz) and translated by ``dt`` (camera
    axes, m)."""
    M = np.eye(4)
    M[:3, :3] = cv2.Rodrigues(np.radians(deg))[0]
    M[:3, 3] = dt
    return np.asarray(M @ T)


@pytest.mark.slow
def test_distance_from_rendered_probe_views() -> None:
    cam = _camera()
    T_ref = board_pose(8.0, -5.0, 3.0, 0.45, CENTRE)
    sensor = SceneSensor(cam, "scene")
    sensor.use(build_reference(cam, _render(T_ref, 0), "orb"))
    # the camera moved 20 mm sideways (the plane moves -20 mm in its frame)
    probe = _moved(T_ref, [-0.02, 0.0, 0.0], [0, 0, 0])
    mt = sensor.tracked_homography(_render(probe, 1))
    assert mt is not None
    dist, normal, _ = distance_from_probe(mt.H, mt.m1, 0.02)
    n_true = T_ref[:3, 2]
    assert dist == pytest.approx(float(n_true @ T_ref[:3, 3]), rel=0.01)
    assert np.degrees(np.arccos(min(1.0, float(normal @ n_true)))) < 1.0


# ---- the sensor ------------------------------------------------------------------------------


def _reference(T_ref: np.ndarray, features: str = "orb") -> tuple[SceneSensor, SceneReference]:
    cam = _camera()
    n = T_ref[:3, 2]
    ref = build_reference(
        cam,
        _render(T_ref, 0),
        features,  # type: ignore[arg-type]
        normal=n,
        distance=float(n @ T_ref[:3, 3]),
    )
    return SceneSensor(cam, f"scene:{features}", ref), ref


@pytest.mark.parametrize("features", ["orb", "sift"])
@pytest.mark.slow
def test_scene_pose_against_the_reference(features: str) -> None:
    T_ref = board_pose(8.0, -5.0, 3.0, 0.45, CENTRE)
    sensor, ref = _reference(T_ref, features)
    for k, (dt, deg) in enumerate(
        [
            ([0, 0, 0], [0, 0, 0]),
            ([0.01, -0.005, 0.007], [0.6, -0.5, 0.3]),
            ([0.0, 0.02, 0.0], [2, 0, 0]),
        ]
    ):
        T = _moved(T_ref, dt, deg)
        expected = T @ np.linalg.inv(T_ref) @ ref.T_cs  # the scene frame S in the camera
        for tracking in (False, True):
            if not tracking:
                sensor.use(ref)  # forget the last pose: features and homography
            m = sensor.measure(_render(T, 10 + k))
            assert m is not None, sensor.last_reason
            err_mm, err_deg = pose_error(m.T_cw, expected)
            assert err_mm < 0.05 and err_deg < 0.01, (k, tracking)
            assert m.reprojection_rms_px < 0.5
            assert np.all(np.isfinite(m.covariance)) and np.all(np.diag(m.covariance) > 0)


def test_a_repeated_texture_is_refused() -> None:
    tile = natural_texture((250, 250), 5)
    tiled = PlaneTexture(np.tile(tile, (8, 11)).astype(np.float32), -0.3, -0.25, 0.0003)
    T = board_pose(8.0, -5.0, 3.0, 0.45, CENTRE)
    with pytest.raises(VisionError, match="repeats"):
        build_reference(_camera(), _render(T, 0, tiled), "orb")
    build_reference(_camera(), _render(T, 0), "orb")  # the natural texture is accepted


@pytest.mark.slow
def test_a_view_of_another_place_is_refused() -> None:
    T_ref = board_pose(8.0, -5.0, 3.0, 0.45, CENTRE)
    sensor, ref = _reference(T_ref)
    other = PlaneTexture(natural_texture((2000, 2667), 7), -0.3, -0.25, 0.0003)
    assert sensor.measure(_render(T_ref, 3, other)) is None
    assert "matches" in (sensor.last_reason or "")
    # the same wall, 25 cm to the side (half the view still overlaps): the right pose
    sensor.use(ref)
    aside = _moved(T_ref, [-0.25, 0.0, 0.0], [0, 0, 0])
    m = sensor.measure(_render(aside, 4))
    assert m is not None, sensor.last_reason
    err_mm, err_deg = pose_error(m.T_cw, aside @ np.linalg.inv(T_ref) @ ref.T_cs)
    assert err_mm < 0.1 and err_deg < 0.05
    # 60 cm to the side: no overlap with the reference view
    sensor.use(ref)
    elsewhere = _moved(T_ref, [-0.6, 0.0, 0.0], [0, 0, 0])
    assert sensor.measure(_render(elsewhere, 4)) is None
    assert sensor.last_reason
    # and after a good pose (tracking), a jump to another place is refused too
    sensor.use(ref)
    assert sensor.measure(_render(T_ref, 5)) is not None
    assert sensor.measure(_render(T_ref, 6, other)) is None


def test_the_reference_survives_the_target_file() -> None:
    T_ref = board_pose(8.0, -5.0, 3.0, 0.45, CENTRE)
    sensor, ref = _reference(T_ref)
    d = json.loads(json.dumps(ref.to_dict()))
    back = SceneReference.from_dict(d)
    assert np.array_equal(back.image, ref.image)
    assert np.allclose(back.keypoints, ref.keypoints, atol=1e-3)
    assert np.array_equal(back.descriptors, ref.descriptors)
    assert np.allclose(back.T_cs, ref.T_cs)
    bound = sensor.with_reference(d)
    assert bound.measure(_render(T_ref, 9)) is not None
    with pytest.raises(VisionError, match="no reference"):
        sensor.with_reference(None)
    with pytest.raises(VisionError, match="scene reference"):
        SceneReference.from_dict({**d, "descriptors": "not base64!"})


def test_scene_frame_faces_the_plane() -> None:
    n = _unit([0.1, -0.2, 1.0])
    T = scene_frame(n, 0.5)
    assert np.allclose(T[:3, 2], n) and np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
    assert float(n @ T[:3, 3]) == pytest.approx(0.5)  # the origin lies on the plane
    with pytest.raises(VisionError, match="does not face"):
        scene_frame(np.array([1.0, 0.0, 0.0]), 0.5)


def test_scene_specs() -> None:
    p = Pattern.parse("scene")
    assert (p.kind, p.features, p.distance) == ("scene", "orb", None)
    assert Pattern.parse("scene:sift:400").distance == pytest.approx(0.4)
    assert isinstance(make_sensor(_camera(), "scene"), SceneSensor)
    for bad, words in [("scene:surf", "unknown features"), ("scene:orb:0", "positive")]:
        with pytest.raises(VisionError, match=words):
            Pattern.parse(bad)
    with pytest.raises(VisionError, match="no corners"):
        p.detect(np.zeros((10, 10), np.uint8))


# ---- on the simulated cell ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cell", "distance"),
    [(HOMING, 0.4), (FACADE, 0.4)],
    ids=["homing", "facade"],
)
@pytest.mark.slow
def test_record_and_reference_a_scene(cell: Path, distance: float, tmp_path: Path) -> None:
    cfg = fast_cfg(cell, window_s=2.5, strategy="jacobian")
    cfg = cfg.with_overrides(pattern=Pattern.parse("scene"))
    rt = open_cell(cfg, fast=True)
    start = rt.sim.true_pose
    target = record(rt)
    # the probe move came back, and measured the plane's distance
    dp, de = pose_difference(rt.sim.true_pose, start)
    assert np.abs(dp).max() < 1e-6 and np.abs(de).max() < 1e-6
    scene = target.extra["scene"]
    assert scene["scale_source"] == "probe" and scene["normal_source"] == "probe"
    assert scene["distance_m"] == pytest.approx(distance, rel=0.02)
    assert target.pattern == "scene:orb"
    perturb(rt.sim.drift, rt.controller, cfg.mounting, *default_perturbation(cfg), cfg.limits)
    rt.clock.sleep(cfg.procedure.settle_s)
    res = reference(rt, target, tmp_path)
    assert res.converged, res.message
    assert res.iterations <= 8
    dp, de = pose_difference(rt.sim.true_pose, rt.sim.truth.target_pose)
    assert np.abs(dp).max() < 0.3e-3
    assert np.degrees(np.abs(de)).max() < 0.02


def _true_normal(rt: object) -> np.ndarray:
    """The simulated plane's unit normal in the camera frame now, pointing away from it."""
    T = rt.sim.T_cw_true(rt.sim.true_pose)  # type: ignore[attr-defined]
    n = np.asarray(T[:3, 2], dtype=np.float64)
    return n if float(n @ T[:3, 3]) > 0 else -n


@pytest.mark.slow
def test_a_given_distance_sets_the_scale_and_the_probe_measures_the_normal() -> None:
    cfg = fast_cfg(FACADE, window_s=1.0).with_overrides(pattern=Pattern.parse("scene:orb:400"))
    rt = open_cell(cfg, fast=True)
    start = rt.sim.true_pose
    n_true = _true_normal(rt)
    target = record(rt)
    scene = target.extra["scene"]
    assert scene["scale_source"] == "given"
    assert scene["distance_m"] == pytest.approx(0.4)
    # the normal was measured by the probe move (there and back), not assumed [0, 0, 1]
    dp, de = pose_difference(rt.sim.true_pose, start)
    assert np.abs(dp).max() < 1e-6 and np.abs(de).max() < 1e-6
    assert scene["normal_source"] == "probe"
    n = np.array(scene["normal"])
    assert np.degrees(np.arccos(min(1.0, float(n @ n_true)))) < 1.0
    tilt = np.degrees(np.arccos(n_true[2]))
    assert scene["normal_tilt_deg"] == pytest.approx(tilt, abs=1.0)
    assert SceneReference.from_dict(scene).normal_source == "probe"


def test_a_lost_scene_says_why(tmp_path: Path) -> None:
    cfg = fast_cfg(FACADE, window_s=0.5).with_overrides(pattern=Pattern.parse("scene:orb:400"))
    rt = open_cell(cfg, fast=True)
    record(rt)
    rt.sim.camera.occluded = True  # the camera sees a grey wall
    with pytest.raises(ProcedureError, match="pattern lost.*last frame: only"):
        measure_window(
            rt.source, rt.sensor, rt.clock, window_s=0.5, mounting=cfg.mounting, min_frames=3
        )


def test_the_scene_cell_loads() -> None:
    cfg = load_cell(FACADE.with_name("facade-scene.toml"))
    assert cfg.pattern.kind == "scene" and cfg.mounting == "camera_on_platform"
    assert isinstance(make_sensor(cfg.camera, cfg.pattern), SceneSensor)


def test_almost_no_motion_is_not_refused() -> None:
    # the reference view itself, with noise: |t/d| at the noise floor, the normal is noise
    rng = np.random.default_rng(5)
    n = np.array([0.0, 0.0, 1.0])
    m1 = _rays(n)
    rays = np.c_[m1, np.ones(len(m1))]
    no_visible = 0
    for _ in range(50):
        H = np.eye(3) + rng.normal(0.0, 1e-3, (3, 3))
        _, _, ts, ns = cv2.decomposeHomographyMat(
            H / np.linalg.svd(H, compute_uv=False)[1], np.eye(3)
        )
        no_visible += all(np.mean(rays @ v.reshape(3) > 0) < 0.95 for v in ns)
        dec = decompose_homography(H, m1, normal=n)
        assert _angle_deg(dec.R) < 0.3
        assert np.linalg.norm(dec.t_over_d) < 0.01
    assert no_visible > 0  # some of them had no solution with every point in front


@pytest.mark.slow
def test_the_live_view_shows_and_watches_a_scene(tmp_path: Path) -> None:
    cfg = fast_cfg(FACADE, window_s=1.0, strategy="jacobian")
    cfg = cfg.with_overrides(pattern=Pattern.parse("scene:orb:400"))
    rt = open_cell(cfg, fast=True)
    target = record(rt)
    # at the target, the ghost (the reference corners) lies on the corners tracked now
    ghost = ghost_points(rt.sensor.camera, rt.sensor.pattern, target, cfg.mounting)
    seen = rt.sensor.detect(rt.source.latest().gray)
    assert seen is not None and len(seen.ids) > 100
    assert np.median(np.linalg.norm(ghost[seen.ids] - seen.image_points, axis=1)) < 0.2
    # off the target, through the view's watched sensor: measured against the reference
    perturb(rt.sim.drift, rt.controller, cfg.mounting, *default_perturbation(cfg), cfg.limits)
    rt.clock.sleep(cfg.procedure.settle_s)
    view = LiveView()
    seen_by_view: list[object] = []
    with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
        watched = view.attach(rt, target, run.log)
        watched.sensor._on_measure = seen_by_view.append  # type: ignore[attr-defined]
        res = run.reference(watched, target)
    view.close()
    assert res.converged, res.message
    assert len(seen_by_view) > 10 and all(m is not None for m in seen_by_view)


@pytest.mark.parametrize(
    ("H", "words"),
    [(np.diag([1.0, 1.0, 0.01]), "spread"), (np.diag([1.0, -1.0, 1.0]), "mirrors")],
    ids=["near_singular", "mirrored"],
)
def test_a_degenerate_homography_is_lost_not_a_pose(
    H: np.ndarray, words: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    T_ref = board_pose(8.0, -5.0, 3.0, 0.45, CENTRE)
    sensor, _ = _reference(T_ref)
    img = _render(T_ref, 3)
    assert sensor.match(img) is not None

    def fit(src: np.ndarray, *a: object, **k: object) -> tuple[np.ndarray, np.ndarray]:
        return H, np.ones((len(src), 1), np.uint8)

    monkeypatch.setattr(cv2, "findHomography", fit)  # the module the sensor calls
    sensor.use(sensor.reference)  # type: ignore[arg-type]
    assert sensor.measure(img) is None
    assert "degenerate" in (sensor.last_reason or "") and words in (sensor.last_reason or "")


def test_a_board_target_is_not_referenced_with_a_scene_nor_back(tmp_path: Path) -> None:
    board = fast_cfg(FACADE, window_s=0.5)
    rt = open_cell(board, fast=True)
    target = record(rt)
    scene_rt = open_cell(board.with_overrides(pattern=Pattern.parse("scene:orb:400")), fast=True)
    with pytest.raises(InputError, match="recorded with pattern 'chessboard"):
        reference(scene_rt, target, tmp_path)
    scene_target = record(scene_rt)
    with pytest.raises(InputError, match="recorded with pattern 'scene:orb:400'"):
        reference(rt, scene_target, tmp_path)


def test_the_warp_into_the_reference_geometry_follows_the_distortion() -> None:
    """``warp_to_reference`` on a distorted camera (a 16 px grid of the mapping, interpolated)
    against the exact mapping of every pixel; ``needs_warp`` tells a turn from a shift."""
    from cableref.vision.homography import needs_warp, plane_transfer, warp_to_reference

    k = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
    cam = Camera(k, np.array([-0.25, 0.08, 0.0, 0.0, 0.0]), (320, 240))
    img = cv2.GaussianBlur(
        np.random.default_rng(3).integers(0, 256, (240, 320)).astype(np.uint8), (0, 0), 2.0
    )
    z = np.eye(3)[2]
    H = _homography(rot("z", 6.0) @ rot("x", 4.0), np.array([0.02, -0.01, 0.03]), z, 1.0)
    assert needs_warp(cam, H)
    assert not needs_warp(cam, _homography(np.eye(3), np.array([0.002, 0.0, 0.0]), z, 1.0))
    ys, xs = np.mgrid[0:240, 0:320]
    exact = plane_transfer(cam, H, np.c_[xs.ravel(), ys.ravel()].astype(np.float64))
    m = exact.reshape(240, 320, 2).astype(np.float32)
    want = cv2.remap(img, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderValue=0)
    got = warp_to_reference(cam, H, img)
    inside = (want > 0) & (got > 0)
    inside[:8] = inside[-8:] = False
    inside[:, :8] = inside[:, -8:] = False
    assert inside.mean() > 0.7
    assert np.abs(got.astype(float) - want)[inside].mean() < 0.2  # half a pixel off: 1.5
