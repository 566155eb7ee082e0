"""Septic trajectories and the sampler through the public API (issue 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cableref as cr
from cableref import rotation as rot
from cableref.robot.trajectory import PEAK_ACCELERATION, PEAK_JERK, PEAK_VELOCITY, septic

START = np.array([0.1, 0.2, 1.0, 0.05, -0.05, 0.2])
END = np.array([-0.2, 0.4, 1.3, -0.1, 0.1, -0.3])


def test_septic_law() -> None:
    assert septic(0.0) == (0.0, 0.0, 0.0, 0.0)
    s1 = septic(1.0)
    assert s1[0] == pytest.approx(1.0, abs=1e-15) and max(map(abs, s1[1:])) < 1e-12
    assert septic(0.5)[1] == pytest.approx(35 / 16)
    taus = np.linspace(0, 1, 20001)
    vals = np.array([septic(t) for t in taus])
    for k, peak in ((1, PEAK_VELOCITY), (2, PEAK_ACCELERATION), (3, PEAK_JERK)):
        assert np.abs(vals[:, k]).max() == pytest.approx(peak, rel=1e-6)
    # derivatives agree with finite differences of the level below
    for k in range(3):
        num = np.gradient(vals[:, k], taus)
        np.testing.assert_allclose(num[5:-5], vals[5:-5, k + 1], atol=2e-3)


def test_endpoints_line_geodesic_and_ik(ipanema: cr.Robot) -> None:
    traj = cr.Trajectory(ipanema, START, END, duration=1.5)
    s = traj.sample(0.001)
    assert s.t.shape == (1501,) and s.poses.shape == (1501, 6) and s.lengths.shape == (1501, 8)
    assert s.t[0] == 0.0 and s.t[-1] == 1.5
    np.testing.assert_allclose(s.poses[0], START, atol=1e-14)
    np.testing.assert_allclose(s.poses[-1], END, atol=1e-14)
    # position on the line
    line = END[:3] - START[:3]
    rel = s.poses[:, :3] - START[:3]
    assert np.abs(np.cross(rel, line)).max() < 1e-12
    # orientation on the geodesic: R(t) R0^T about one fixed axis, by the angle s(t) * theta
    R0 = rot.matrix_from_euler(START[3:])
    w = rot.log(rot.matrix_from_euler(END[3:]) @ R0.T)
    for k in range(0, 1501, 25):
        v = rot.log(rot.matrix_from_euler(s.poses[k, 3:]) @ R0.T)
        sk = traj.profile(s.t[k])[0]
        np.testing.assert_allclose(v, sk * w, atol=1e-9)
    # lengths are the IK of the sampled poses
    np.testing.assert_allclose(s.lengths, ipanema.ik(s.poses), atol=1e-9)
    # velocities: zero at both ends, equal to the derivative of the lengths
    assert np.abs(s.velocities[[0, -1]]).max() < 1e-12
    num = np.gradient(s.lengths, s.t, axis=0)
    np.testing.assert_allclose(num[2:-2], s.velocities[2:-2], atol=1e-5)


def test_zero_derivatives_at_ends_and_continuous_jerk(ipanema: cr.Robot) -> None:
    traj = cr.Trajectory(ipanema, START, END, duration=1.0)
    for t in (0.0, 1.0):
        p = traj.profile(t)
        assert max(abs(x) for x in p[1:]) < 1e-9
    ts = np.linspace(0, 1, 100001)
    jerk = np.array([traj.profile(t)[3] for t in ts[::50]])
    # no jumps: neighbouring samples differ by at most the jerk's slope times the spacing
    assert np.abs(np.diff(jerk)).max() < 0.01 * np.abs(jerk).max()
    # the sampled position's third difference matches the analytic jerk
    dt = 0.001
    s = traj.sample(dt)
    x = s.poses[:, 0]
    j_num = np.diff(x, 3) / dt**3
    j_ana = np.array([traj.profile(t + 1.5 * dt)[3] for t in s.t[:-3]]) * (END[0] - START[0])
    np.testing.assert_allclose(j_num, j_ana, atol=0.02 * np.abs(j_ana).max())


def test_duration_from_limits_respects_every_limit(ipanema: cr.Robot) -> None:
    lim = cr.MotionLimits(
        linear_velocity_m_s=0.2,
        linear_acceleration_m_s2=0.4,
        linear_jerk_m_s3=2.0,
        angular_velocity_rad_s=0.3,
        angular_acceleration_rad_s2=1.0,
        angular_jerk_rad_s3=5.0,
    )
    traj = cr.Trajectory(ipanema, START, END, limits=lim)
    T = traj.duration
    assert T >= 0.2 and abs(round(T / 0.001) - T / 0.001) < 1e-6
    dt = 0.001
    s = traj.sample(dt)
    pos = s.poses[:, :3]
    R0 = rot.matrix_from_euler(START[3:])
    ang = np.array([np.linalg.norm(rot.log(rot.matrix_from_euler(p[3:]) @ R0.T)) for p in s.poses])
    for series, (v, a, j) in (
        (np.linalg.norm(pos - pos[0], axis=1), lim.as_tuple()[:3]),
        (ang, lim.as_tuple()[3:]),
    ):
        d1 = np.diff(series) / dt
        d2 = np.diff(series, 2) / dt**2
        d3 = np.diff(series, 3) / dt**3
        assert np.abs(d1).max() <= v * 1.001
        assert np.abs(d2).max() <= a * 1.001
        assert np.abs(d3).max() <= j * 1.01
    # one cycle shorter would break a limit: the duration is the shortest
    dist = np.linalg.norm(END[:3] - START[:3])
    theta = np.linalg.norm(rot.log(rot.matrix_from_euler(END[3:]) @ R0.T))
    need = max(
        dist * PEAK_VELOCITY / 0.2,
        math.sqrt(dist * PEAK_ACCELERATION / 0.4),
        (dist * PEAK_JERK / 2.0) ** (1 / 3),
        theta * PEAK_VELOCITY / 0.3,
        math.sqrt(theta * PEAK_ACCELERATION / 1.0),
        (theta * PEAK_JERK / 5.0) ** (1 / 3),
    )
    assert need <= T < need + 0.001 + 1e-9


def test_joint_space(ipanema: cr.Robot) -> None:
    end = START + [0.01, -0.01, 0.02, 0.01, 0.0, -0.01]
    traj = cr.Trajectory(ipanema, START, end, duration=0.5, space="joint")
    s = traj.sample(0.001)
    l0, l1 = ipanema.ik(START), ipanema.ik(end)
    sv = np.array([traj.profile(t)[0] for t in s.t])
    np.testing.assert_allclose(s.lengths, l0 + sv[:, None] * (l1 - l0), atol=1e-12)
    np.testing.assert_allclose(s.poses[-1], end, atol=1e-6)
    with pytest.raises(cr.CablerefError, match="space"):
        cr.Trajectory(ipanema, START, end, duration=0.5, space="cartesian")


def test_sampler_matches_batch(ipanema: cr.Robot) -> None:
    traj = cr.Trajectory(ipanema, START, END, duration=0.3)
    batch = traj.sample(0.001)
    got = list(traj.sampler(0.001))
    assert len(got) == len(batch.t)
    np.testing.assert_array_equal([t for t, _ in got], batch.t)
    np.testing.assert_allclose(np.array([lg for _, lg in got]), batch.lengths, atol=1e-12)
    sp = traj.sampler(0.001)
    out = np.zeros(8)
    rows = []
    while (t := sp.next_into(out)) is not None:
        rows.append(out.copy())
    assert sp.progress == (301, 301) and t is None
    np.testing.assert_allclose(np.array(rows), batch.lengths, atol=1e-12)
    with pytest.raises(cr.CablerefError, match="out"):
        traj.sampler(0.001).next_into(np.zeros(7))


def test_refuses_moves_leaving_limits(ipanema: cr.Robot) -> None:
    start = np.array([0.0, 0.0, 1.0, 0, 0, 0])
    far = np.array([8.0, 5.0, 2.9, 0, 0, 0])  # cable 1 below its 1 m minimum near the end
    traj = cr.Trajectory(ipanema, start, far, duration=2.0)
    for call in (traj.sample, traj.sampler, traj.check):
        with pytest.raises(cr.TrajectoryError, match=r"cable 1: length .* at t = \d"):
            call(0.001)


def test_workspace_box(ipanema: cr.Robot) -> None:
    d = ipanema.to_dict()
    d["workspace"] = ([-1.0, -1.0, 0.5], [1.0, 1.0, 1.5])
    robot = cr.Robot.from_dict(d)
    traj = cr.Trajectory(robot, [0, 0, 1, 0, 0, 0], [0, 0, 1.6, 0, 0, 0], duration=1.0)
    with pytest.raises(cr.TrajectoryError, match=r"position z = .* leaves the workspace"):
        traj.sample()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"start": [0, 0, np.nan, 0, 0, 0]}, r"start\[2\] is not finite"),
        ({"end": [0, 0, 1, 0, 0]}, r"end: expected shape \(6,\)"),
        ({"duration": 0.0}, "duration: must be a finite number > 0"),
        ({"duration": -1.0}, "duration"),
        ({"duration": float("nan")}, "duration"),
        ({"limits": {"linear_velocity_m_s": 0.0}}, "limits.linear_velocity"),
        ({"limits": {"speed": 1.0}}, "unknown key 'speed'"),
        ({"min_duration": 0.0}, "min_duration"),
    ],
)
def test_bad_inputs(ipanema: cr.Robot, kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"start": START, "end": END}
    args.update(kwargs)
    with pytest.raises(cr.CablerefError, match=match):
        cr.Trajectory(ipanema, **args)  # type: ignore[arg-type]


@pytest.mark.parametrize("dt", [0.0, -0.001, float("nan"), float("inf")])
def test_bad_dt(ipanema: cr.Robot, dt: float) -> None:
    traj = cr.Trajectory(ipanema, START, END, duration=1.0)
    for call in (traj.sample, traj.sampler, traj.check):
        with pytest.raises(cr.CablerefError, match="dt"):
            call(dt)


def test_zero_length_move(ipanema: cr.Robot) -> None:
    traj = cr.Trajectory(ipanema, START, START)
    assert traj.duration == pytest.approx(0.2)
    s = traj.sample()
    assert len(s.t) == 201
    np.testing.assert_allclose(s.poses, np.tile(START, (201, 1)), atol=1e-14)
    assert np.abs(s.velocities).max() == 0.0
    st = traj.at(0.1)
    np.testing.assert_allclose(st.lengths, ipanema.ik(START), atol=1e-12)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("linear_velocity_m_s", 0.0, r"limits\.linear_velocity_m_s: must be >= 0\.0001, got 0"),
        ("linear_jerk_m_s3", 1e6, r"limits\.linear_jerk_m_s3: must be in \[0\.0001, 10000\]"),
        ("angular_velocity_rad_s", float("nan"), "limits.angular_velocity_rad_s: must be a finite"),
        ("angular_jerk_rad_s3", True, "limits.angular_jerk_rad_s3: must be a finite number"),
        ("linear_acceleration_m_s2", "1", "limits.linear_acceleration_m_s2: must be a finite"),
    ],
)
def test_motion_limits_check_themselves(field: str, value: object, match: str) -> None:
    # The bounds are the dataclass's own, so code, a cell file and an option meet the same rules.
    with pytest.raises(cr.ConfigError, match=match):
        cr.MotionLimits(**{field: value})  # type: ignore[arg-type]
    assert cr.MotionLimits(**{field: 1}).as_tuple() == tuple(  # type: ignore[arg-type]
        1.0 if f == field else getattr(cr.MotionLimits(), f)
        for f in cr.MotionLimits.__dataclass_fields__
    )
