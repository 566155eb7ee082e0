"""Rotations in the convention of docs/DESIGN.md and the pose-error algebra (paper eqs. 6 to 9).

``R = Rz(c) @ Ry(b) @ Rx(a)``: rotations about the fixed axes x, then y, then z of H_O. All
functions run in the Rust core (nalgebra).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cableref import _core
from cableref.base.arrays import F64, as_f64, check_shape


def _vec(x: ArrayLike, name: str, n: int) -> F64:
    return check_shape(as_f64(x, name), name, (n,))


def _mat(x: ArrayLike, name: str) -> F64:
    return check_shape(as_f64(x, name), name, (3, 3))


def matrix_from_euler(abc: ArrayLike) -> F64:
    """``Rz(c) Ry(b) Rx(a)`` from ``[a, b, c]`` (rad)."""
    return _core.matrix_from_euler(_vec(abc, "abc", 3))


def euler_from_matrix(R: ArrayLike) -> F64:
    """``[a, b, c]`` (rad, ``b`` in [-pi/2, pi/2]) of a rotation matrix."""
    return _core.euler_from_matrix(_mat(R, "R"))


def elementary(axis: int, angle: float) -> F64:
    """Rotation about axis 0, 1 or 2 (x, y, z) of H_O."""
    return _core.elementary(int(axis), float(angle))


def quaternion_from_matrix(R: ArrayLike) -> F64:
    """Unit quaternion ``[w, x, y, z]``."""
    return _core.quaternion_from_matrix(_mat(R, "R"))


def matrix_from_quaternion(q: ArrayLike) -> F64:
    return _core.matrix_from_quaternion(_vec(q, "q", 4))


def log(R: ArrayLike) -> F64:
    """Rotation vector (axis times angle) of a rotation matrix."""
    return _core.log_rotation(_mat(R, "R"))


def exp(v: ArrayLike) -> F64:
    """Rotation matrix of a rotation vector."""
    return _core.exp_rotation(_vec(v, "v", 3))


def angle_between(R1: ArrayLike, R2: ArrayLike) -> float:
    """Geodesic angle (rad) between two rotations."""
    return float(np.linalg.norm(log(_mat(R1, "R1") @ _mat(R2, "R2").T)))


#: Eqs. 6 to 9: ``E`` (3 x 3), the Euler triplet of ``E^T`` (rad), ``dc_O`` (m); the core's typed
#: error, which the correction laws take as it is (``PoseError(E=..., euler_et=..., dc_o=...)``).
PoseError = _core.PoseError


def pose_error(
    R_og: ArrayLike, R_gp: ArrayLike, R_gp_star: ArrayLike, c: ArrayLike, c_star: ArrayLike
) -> PoseError:
    """The error of the measured ``(c, R_gp)`` against the stored ``(c*, R_gp*)``."""
    return _core.pose_error(
        _mat(R_og, "R_og"),
        _mat(R_gp, "R_gp"),
        _mat(R_gp_star, "R_gp_star"),
        _vec(c, "c", 3),
        _vec(c_star, "c_star", 3),
    )
