"""Rotation helpers and the pose-error algebra (eqs. 6 to 9)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cableref as cr
from cableref import rotation as rot


def explicit(abc: np.ndarray) -> np.ndarray:
    a, b, c = abc
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    Rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def test_convention_and_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        abc = rng.uniform([-3.1, -1.5, -3.1], [3.1, 1.5, 3.1])
        R = rot.matrix_from_euler(abc)
        np.testing.assert_allclose(R, explicit(abc), atol=1e-14)
        np.testing.assert_allclose(rot.euler_from_matrix(R), abc, atol=1e-12)
        np.testing.assert_allclose(
            rot.matrix_from_quaternion(rot.quaternion_from_matrix(R)), R, atol=1e-12
        )
        np.testing.assert_allclose(rot.exp(rot.log(R)), R, atol=1e-12)


def test_elementary() -> None:
    np.testing.assert_allclose(rot.elementary(2, 0.3), explicit(np.array([0, 0, 0.3])), atol=1e-15)
    np.testing.assert_allclose(
        rot.elementary(0, -0.2), explicit(np.array([-0.2, 0, 0])), atol=1e-15
    )
    with pytest.raises(cr.CablerefError, match="axis"):
        rot.elementary(3, 0.1)


def test_pose_error_known_pair() -> None:
    """R_og a quarter turn about z; P' tilted 0.5 deg about x of G: E^T is -0.5 deg about y of O."""
    R_og = rot.elementary(2, np.pi / 2)
    R_gp = rot.elementary(0, np.radians(0.5))
    err = rot.pose_error(R_og, R_gp, np.eye(3), [0.002, 0, 0], [0, 0, 0])
    np.testing.assert_allclose(err.euler_et, [0, -np.radians(0.5), 0], atol=1e-12)
    np.testing.assert_allclose(err.dc_o, [0, 0.002, 0], atol=1e-15)
    np.testing.assert_allclose(err.E, R_og @ R_gp @ R_og.T, atol=1e-15)
    # eq. 10: E^T applied to the current orientation of P' in O gives the target one
    R_op = R_og @ R_gp
    np.testing.assert_allclose(err.E.T @ R_op, R_og @ np.eye(3), atol=1e-12)


@pytest.mark.parametrize(
    ("func", "args", "match"),
    [
        (rot.euler_from_matrix, (np.diag([1.0, 1.0, -1.0]),), "determinant"),
        (rot.euler_from_matrix, (np.eye(3) * 1.1,), "not a rotation"),
        (rot.euler_from_matrix, (np.eye(2),), r"R: expected shape \(3, 3\)"),
        (rot.matrix_from_euler, ([0.1, np.nan, 0],), r"abc\[1\] is not finite"),
        (rot.matrix_from_quaternion, ([0, 0, 0, 0],), "zero norm"),
        (rot.matrix_from_euler, ([0.1, 0.2],), r"abc: expected shape \(3,\)"),
    ],
)
def test_bad_inputs(func, args, match) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(cr.CablerefError, match=match):
        func(*args)


def test_pose_error_refuses_non_rotation() -> None:
    with pytest.raises(cr.CablerefError, match="R_gp_star"):
        rot.pose_error(np.eye(3), np.eye(3), 2 * np.eye(3), [0, 0, 0], [0, 0, 0])


def test_pose_error_is_the_cores_typed_error() -> None:
    from cableref import _core
    from cableref.robot.rotation import PoseError, elementary, pose_error

    R_og = elementary(2, math.pi / 2)
    e = pose_error(R_og, elementary(0, math.radians(0.5)), np.eye(3), [0.001, 0, 0], [0, 0, 0])
    assert isinstance(e, _core.PoseError) and PoseError is _core.PoseError
    np.testing.assert_allclose(e.euler_et, [0.0, -math.radians(0.5), 0.0], atol=1e-12)
    np.testing.assert_allclose(e.dc_o, [0.0, 0.001, 0.0], atol=1e-15)
    assert e.E.shape == (3, 3)
    # built by hand (tests, callers): lists are taken, a non-rotation E is refused
    h = PoseError(E=np.eye(3), euler_et=[0, 0, 1], dc_o=(0.0, 0.0, 0.0))
    assert h.euler_et.dtype == np.float64 and h.euler_et[2] == 1.0
    with pytest.raises(cr.CablerefError, match="E"):
        PoseError(E=2 * np.eye(3), euler_et=[0, 0, 0], dc_o=[0, 0, 0])
    with pytest.raises(cr.CablerefError, match="dc_o"):
        PoseError(E=np.eye(3), euler_et=[0, 0, 0], dc_o=[0, 0])
