"""Robot files, IK and FK through the public API."""

from __future__ import annotations

import importlib.resources
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from conftest import IPANEMA

TEXT = IPANEMA.read_text()


def reference_ik(robot: cr.Robot, pose: np.ndarray) -> np.ndarray:
    """docs/DESIGN.md's formula, written independently in NumPy (hypot, two acos)."""
    a, b, c = pose[3:]
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    R = Rz @ Ry @ Rx
    out = []
    for i in range(robot.n_cables):
        z = robot.pulley_axis[i] / np.linalg.norm(robot.pulley_axis[i])
        x = robot.pulley_ref[i] - z * (robot.pulley_ref[i] @ z)
        x /= np.linalg.norm(x)
        RA = np.column_stack([x, np.cross(z, x), z])
        p = pose[:3] + R @ robot.platform[i]
        v = RA.T @ (p - robot.base[i])
        rho, h, rp = np.hypot(v[0], v[1]), v[2], robot.pulley_radius[i]
        d = np.hypot(rho - rp, h)
        lf = np.sqrt(d * d - rp * rp)
        out.append(rp * (np.arccos(lf / d) + np.arccos(h / d)) + lf)
    return np.array(out)


def random_poses(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.array([-3.0, -2.0, -0.3, -0.4, -0.4, -0.6])
    hi = np.array([3.0, 2.0, 2.5, 0.4, 0.4, 0.6])
    return lo + (hi - lo) * rng.random((n, 6))


def test_package_robot_file_loads_same_as_example() -> None:
    """The robot file installed with the package is the one the examples use."""
    packaged = importlib.resources.files("cableref") / "data" / "robots" / "ipanema3.toml"
    a = cr.Robot.from_toml_str(packaged.read_text(encoding="utf-8"))
    b = cr.Robot.from_toml(IPANEMA)
    assert a.n_cables == b.n_cables == 8
    np.testing.assert_array_equal(a.base, b.base)
    assert a.name == "IPAnema 3"
    assert a.mass == 30.0
    # pulley_ref is made orthogonal to the axis and unit length
    assert np.allclose(np.einsum("ij,ij->i", a.pulley_ref, a.pulley_axis), 0.0)
    assert np.allclose(np.linalg.norm(a.pulley_ref, axis=1), 1.0)


def test_ik_matches_independent_formula(ipanema: cr.Robot) -> None:
    poses = random_poses(300)
    batch = ipanema.ik(poses)
    assert batch.shape == (300, 8) and batch.dtype == np.float64
    for x, row in zip(poses, batch, strict=True):
        np.testing.assert_allclose(row, reference_ik(ipanema, x), atol=1e-9, rtol=0)
        np.testing.assert_array_equal(ipanema.ik(x), row)


def test_ik_details_consistent(ipanema: cr.Robot) -> None:
    x = np.array([0.3, -0.2, 1.1, 0.02, -0.05, 0.1])
    d = ipanema.ik_details(x)
    np.testing.assert_allclose(d.lengths, ipanema.ik(x), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d.directions, axis=1), 1.0, atol=1e-12)
    # free length is the distance from platform point to leave point, along u
    seg = d.leave_points - d.platform_points
    np.testing.assert_allclose(np.linalg.norm(seg, axis=1), d.free_lengths, atol=1e-12)
    np.testing.assert_allclose(seg / d.free_lengths[:, None], d.directions, atol=1e-12)
    # leave points lie on their pulley circles: distance r_p from the pulley centre
    assert np.all(d.wrap_angles > 0) and d.within_limits
    np.testing.assert_allclose(d.lengths, 0.1 * d.wrap_angles + d.free_lengths, atol=1e-12)


def test_structure_matrix_is_jacobian_transpose(ipanema: cr.Robot) -> None:
    """dL/dr = -u: a small translation changes lengths by -A^T[:3]^T dr."""
    x = np.array([0.1, 0.2, 1.0, 0.01, 0.02, -0.03])
    A = ipanema.structure_matrix(x)
    assert A.shape == (6, 8)
    h = 1e-6
    for k in range(3):
        dx = np.zeros(6)
        dx[k] = h
        num = (ipanema.ik(x + dx) - ipanema.ik(x - dx)) / (2 * h)
        np.testing.assert_allclose(num, -A[k], atol=1e-7)


def test_fk_round_trip(ipanema: cr.Robot) -> None:
    rng = np.random.default_rng(7)
    for x in random_poses(100, seed=3):
        guess = x + rng.normal(0, [0.02, 0.02, 0.02, 0.01, 0.01, 0.01])
        sol = ipanema.fk_solve(ipanema.ik(x), guess)
        np.testing.assert_allclose(sol.pose[:3], x[:3], atol=1e-7)
        dR = cr.rotation.matrix_from_euler(sol.pose[3:]) @ cr.rotation.matrix_from_euler(x[3:]).T
        assert np.abs(dR - np.eye(3)).max() < 1e-7
        assert sol.iterations < 20 and sol.residual_rms_m < 1e-9
    # default guess (workspace centre or base centroid)
    x = np.array([0.5, -0.5, 1.0, 0.0, 0.05, 0.1])
    np.testing.assert_allclose(ipanema.fk(ipanema.ik(x)), x, atol=1e-7)


def test_fk_refuses_inconsistent_lengths(ipanema: cr.Robot) -> None:
    lengths = ipanema.ik([0, 0, 1, 0, 0, 0])
    lengths[2] += 0.05
    with pytest.raises(cr.KinematicsError, match="residual"):
        ipanema.fk(lengths)
    pose = ipanema.fk(lengths, max_residual=0.1)  # least squares when asked for
    assert np.all(np.isfinite(pose))
    with pytest.raises(cr.CablerefError, match=r"lengths: expected shape \(8,\)"):
        ipanema.fk(lengths[:7])
    with pytest.raises(cr.CablerefError, match="lengths"):
        ipanema.fk(np.full(8, np.inf))
    with pytest.raises(cr.CablerefError, match=r"lengths\[0\]: must be > 0"):
        ipanema.fk(-lengths)


@pytest.mark.parametrize(
    ("original", "replacement", "field"),
    [
        ("pulley_radius = 0.10", "pulley_radius = -0.10", r"cables\[0\]\.pulley_radius"),
        ("base = [-8.544, 5.463, 3.202]", "base = [-8.544, nan, 3.202]", r"cables\[0\]\.base\[1\]"),
        ("pulley_axis = [0.0, 0.0, 1.0]", "pulley_axis = [0.0, 0.0, 0.0]", "pulley_axis"),
        ("pulley_ref = [0.842502, -0.538693, 0.0]", "pulley_ref = [0.0, 0.0, 2.0]", "pulley_ref"),
        ("length_limits = [1.0, 20.0]", "length_limits = [20.0, 1.0]", "length_limits"),
        ("pulley_radius = 0.10", "pully_radius = 0.10", "pully_radius: unknown key"),
        ("platform = [-0.07, 0.648, -0.26]", "", r"cables\[0\]\.platform: missing"),
        ("length_limits = [1.0, 20.0]", "", r"cables\[0\]\.length_limits: missing"),
        ("mass = 30.0", "mass = -1", r"platform\.mass"),
    ],
)
def test_bad_robot_files_name_the_field(
    tmp_path: Path, original: str, replacement: str, field: str
) -> None:
    text = TEXT.replace(original, replacement, 1)
    assert text != TEXT
    p = tmp_path / "robot.toml"
    p.write_text(text)
    with pytest.raises(cr.ConfigError, match=field) as info:
        cr.Robot.from_toml(p)
    assert isinstance(info.value, cr.CablerefError) and isinstance(info.value, ValueError)
    assert str(p) in str(info.value)


def test_pulley_radius_is_required(tmp_path: Path) -> None:
    """Omitted, it used to mean a point anchor: 86 mm of cable length on IPAnema 3's cable 0."""
    p = tmp_path / "robot.toml"
    p.write_text(TEXT.replace("pulley_radius = 0.10", "", 1))
    with pytest.raises(
        cr.ConfigError, match=r"cables\[0\]\.pulley_radius: missing .*0 for a point"
    ):
        cr.Robot.from_toml(p)


def test_duplicate_anchors_are_refused(tmp_path: Path) -> None:
    bases = re.findall(r"^base = \[.*\]", TEXT, flags=re.M)
    p = tmp_path / "robot.toml"
    p.write_text(TEXT.replace(bases[3], bases[1], 1))
    with pytest.raises(cr.ConfigError, match=r"cables\[3\]\.base: the same anchor as cables\[1\]"):
        cr.Robot.from_toml(p)


def test_fewer_than_six_cables(tmp_path: Path) -> None:
    blocks = TEXT.split("[[cables]]")
    p = tmp_path / "five.toml"
    p.write_text("[[cables]]".join(blocks[:6]))
    with pytest.raises(cr.ConfigError, match="at least 6 cables, got 5"):
        cr.Robot.from_toml(p)


def test_unreadable_robot_files(tmp_path: Path) -> None:
    with pytest.raises(cr.ConfigError, match="not found"):
        cr.Robot.from_toml(tmp_path / "missing.toml")
    p = tmp_path / "broken.toml"
    p.write_text("name = 'x'\n[[cables]\n")
    with pytest.raises(cr.ConfigError, match="invalid TOML"):
        cr.Robot.from_toml(p)


def test_point_anchor_defaults(tmp_path: Path) -> None:
    """pulley_radius = 0: a point anchor (eq. 1), no pulley frame needed."""
    lines = [
        "pulley_radius = 0" if ln.strip().startswith("pulley_radius") else ln
        for ln in TEXT.splitlines()
        if not re.match(r"pulley_(axis|ref)", ln.strip())
    ]
    robot = cr.Robot.from_toml_str("\n".join(lines))
    x = np.array([0.2, 0.1, 1.2, 0.0, 0.1, 0.0])
    d = robot.ik_details(x)
    np.testing.assert_allclose(
        d.lengths, np.linalg.norm(robot.base - d.platform_points, axis=1), atol=1e-12
    )


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ([0, 0, 1, 0, 0], r"expected shape \(6,\) or \(N, 6\), got \(5,\)"),
        (np.zeros((3, 5)), r"got \(3, 5\)"),
        ([0, 0, np.nan, 0, 0, 0], r"poses\[2\] is not finite"),
        ([[0, 0, 1, 0, 0, 0], [0, 0, 1, np.inf, 0, 0]], r"poses\[1, 3\] is not finite"),
        (["a", 0, 1, 0, 0, 0], "expected numbers"),
        (np.zeros((2, 2, 6)), "expected shape"),
    ],
)
def test_ik_bad_inputs(ipanema: cr.Robot, value: object, match: str) -> None:
    with pytest.raises(cr.CablerefError, match=match):
        ipanema.ik(value)


@pytest.mark.parametrize(
    "value",
    [
        np.array([0, 0, 1, 0, 0, np.nan]),  # float64 but not finite
        np.array([[0, 0, 1, 0, 0, 0], [0, 0, 1, 0, 0, np.inf]]),  # (N, 6), one not finite
        np.array([[0, 0, 1, 0, np.nan, 0]] * 2).T[:, 0],  # a strided view, not finite
    ],
)
def test_ik_arrays_that_miss_the_fast_path_get_the_checked_errors(
    ipanema: cr.Robot, value: np.ndarray
) -> None:
    with pytest.raises(ValueError, match=r"poses\[[0-9, ]+\] is not finite"):
        ipanema.ik(value)


def test_ik_fast_path_agrees_with_the_converted_inputs(ipanema: cr.Robot) -> None:
    poses = random_poses(20)
    want = np.stack([ipanema._core.ik(p) for p in poses])
    np.testing.assert_array_equal(ipanema.ik(poses), want)  # (N, 6) float64
    np.testing.assert_array_equal(ipanema.ik(poses[3]), want[3])
    np.testing.assert_array_equal(ipanema.ik(poses[3].tolist()), want[3])  # a list
    np.testing.assert_array_equal(
        ipanema.ik(poses.astype(np.float32)),
        ipanema.ik(poses.astype(np.float32).astype(np.float64)),
    )
    strided = np.asfortranarray(poses)[:, :]  # not C-contiguous: converted, same answer
    np.testing.assert_array_equal(ipanema.ik(strided), want)
    col = np.zeros((6, 3))
    col[:, 1] = poses[5]
    np.testing.assert_array_equal(ipanema.ik(col[:, 1]), want[5])  # a strided view
    ro = poses[7].copy()
    ro.setflags(write=False)
    np.testing.assert_array_equal(ipanema.ik(ro), want[7])
    assert ipanema.ik(poses[3]).flags.writeable  # the caller owns the result


def test_ik_unreachable_pose_names_cable(ipanema: cr.Robot) -> None:
    # Cable 0's platform point right at its pulley's anchor.
    b0 = ipanema.platform[0]
    x = np.r_[ipanema.base[0] - b0, 0, 0, 0]
    with pytest.raises(cr.KinematicsError, match="cable 0"):
        ipanema.ik(x)
    with pytest.raises(cr.CablerefError, match="pose"):
        ipanema.ik_details([0, 0, 1, 0, 0, np.nan])


def test_batch_ik_releases_the_gil(ipanema: cr.Robot) -> None:
    """Another Python thread keeps running while a large batch is computed."""
    poses = np.tile(random_poses(1000), (200, 1))
    ticks = []
    stop = threading.Event()

    def ticker() -> None:
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.0005)

    t = threading.Thread(target=ticker)
    t.start()
    time.sleep(0.01)
    n0 = len(ticks)
    t0 = time.perf_counter()
    ipanema.ik(poses)
    elapsed = time.perf_counter() - t0
    n1 = len(ticks)
    stop.set()
    t.join(timeout=5)
    # With the GIL held for the whole batch the ticker could not have run during it.
    assert elapsed > 0.005
    assert n1 - n0 >= 3


def test_from_dict_round_trip_and_perturbation(ipanema: cr.Robot) -> None:
    d = ipanema.to_dict()
    d["base"] = d["base"] + 0.001
    r2 = cr.Robot.from_dict(d)
    x = np.array([0, 0, 1.0, 0, 0, 0])
    assert not np.allclose(r2.ik(x), ipanema.ik(x))
    d["pulley_radius"] = -d["pulley_radius"]
    with pytest.raises(cr.ConfigError, match=r"cables\[0\]\.pulley_radius"):
        cr.Robot.from_dict(d)
