"""Statics of the physical plant: where the platform rests on elastic or sagging cables, the
stiffness there and its modes (docs/DESIGN.md, "The physical plant").

The numerics live in the Rust core (``rust/cableref-core/src/statics.rs``: Newton's method on
the platform's wrench, Irvine's elastic catenary per cable, the stiffness matrix); this module
holds the parameters in a person's units, the mass matrix and the eigenfrequencies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cableref import _core
from cableref.base.arrays import F64, pose6
from cableref.base.errors import KinematicsError
from cableref.robot import Robot
from cableref.robot.rotation import matrix_from_euler

#: Standard gravity (m/s^2), along -z of H_O.
GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class CableModel:
    """The cables and the load of a physical plant (SI units).

    ``catenary`` False: weightless straight elastic cables; True: Irvine's elastic catenary
    under ``weight_n_per_m``."""

    ea_n: float
    weight_n_per_m: float
    catenary: bool
    mass_kg: float
    com_m: tuple[float, float, float]
    #: principal moments of inertia about the centre of mass, along the axes of H_P (kg m^2)
    inertia_kg_m2: tuple[float, float, float]


@dataclass(frozen=True)
class Statics:
    """One equilibrium: the pose, each cable's state and the stiffness matrix there."""

    pose: F64
    iterations: int
    residual_n: float
    tension_platform_n: F64
    tension_pulley_n: F64
    sag_m: F64
    length_m: F64
    slack: tuple[bool, ...]
    force_n: F64
    stiffness: F64

    @property
    def slack_cables(self) -> list[int]:
        return [i for i, s in enumerate(self.slack) if s]


def equilibrium(
    robot: Robot,
    unstrained_m: ArrayLike,
    guess: ArrayLike,
    model: CableModel,
    *,
    frame_scale: float = 1.0,
    frame_centre_m: ArrayLike = (0.0, 0.0, 0.0),
) -> Statics:
    """The rest pose of ``robot``'s platform for unstrained cable lengths ``unstrained_m``,
    from ``guess`` (a pose near it); ``frame_scale`` scales the anchors about
    ``frame_centre_m`` (the frame's thermal expansion). A ``KinematicsError`` when there is none
    near the guess (it names the slack cables)."""
    c = np.asarray(frame_centre_m, dtype=np.float64)
    d = _core.equilibrium(
        robot._core,
        np.ascontiguousarray(unstrained_m, dtype=np.float64),
        pose6(guess, "guess"),
        model.ea_n,
        model.weight_n_per_m,
        model.catenary,
        model.mass_kg,
        model.com_m,
        GRAVITY_M_S2,
        float(frame_scale),
        (float(c[0]), float(c[1]), float(c[2])),
    )
    return Statics(
        pose=np.asarray(d["pose"], dtype=np.float64),
        iterations=int(d["iterations"]),  # type: ignore[call-overload]
        residual_n=float(d["residual_n"]),  # type: ignore[arg-type]
        tension_platform_n=np.asarray(d["tension_platform_n"], dtype=np.float64),
        tension_pulley_n=np.asarray(d["tension_pulley_n"], dtype=np.float64),
        sag_m=np.asarray(d["sag_m"], dtype=np.float64),
        length_m=np.asarray(d["length_m"], dtype=np.float64),
        slack=tuple(bool(s) for s in d["slack"]),  # type: ignore[attr-defined]
        force_n=np.asarray(d["force_n"], dtype=np.float64),
        stiffness=np.asarray(d["stiffness"], dtype=np.float64),
    )


def platform_wrench(
    robot: Robot, pose: ArrayLike, unstrained_m: ArrayLike, model: CableModel
) -> tuple[F64, F64]:
    """The wrench on the platform at ``pose`` (N, N m about P, in H_O) and the stiffness there."""
    w, k = _core.platform_wrench(
        robot._core,
        pose6(pose),
        np.ascontiguousarray(unstrained_m, dtype=np.float64),
        model.ea_n,
        model.weight_n_per_m,
        model.catenary,
        model.mass_kg,
        model.com_m,
        GRAVITY_M_S2,
    )
    return np.asarray(w, dtype=np.float64), np.asarray(k, dtype=np.float64)


def catenary_span(
    span_m: float,
    rise_m: float,
    unstrained_m: float,
    ea_n: float,
    weight_n_per_m: float,
    wrapped_m: float = 0.0,
) -> tuple[float, float, float, float]:
    """One span of Irvine's elastic catenary: ``(H, V, s0, sag)``: the horizontal tension (N),
    the vertical one at the far end (N), the span's unstrained length (m) and its largest
    vertical distance from the chord (m)."""
    return _core.catenary_span(span_m, rise_m, unstrained_m, ea_n, weight_n_per_m, wrapped_m)


def _cross(v: F64) -> F64:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def mass_matrix(pose: ArrayLike, model: CableModel) -> F64:
    """The platform's 6 x 6 mass matrix in the coordinates of the stiffness matrix
    (translation of P and rotation vector, in H_O)."""
    x = pose6(pose)
    R = matrix_from_euler(x[3:])
    c = R @ np.asarray(model.com_m, dtype=np.float64)
    m = model.mass_kg
    ic = R @ np.diag(model.inertia_kg_m2) @ R.T
    cx = _cross(c)
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -m * cx
    M[3:, :3] = m * cx
    M[3:, 3:] = ic - m * cx @ cx
    return M


def modes(stiffness: ArrayLike, mass: ArrayLike) -> tuple[F64, F64]:
    """The undamped modes of ``K phi = w^2 M phi``: angular frequencies (rad/s, ascending) and the
    mode shapes (columns, mass-normalised: ``Phi^T M Phi = I``)."""
    K = np.asarray(stiffness, dtype=np.float64)
    M = np.asarray(mass, dtype=np.float64)
    L = np.linalg.cholesky(M)
    Li = np.linalg.inv(L)
    A = Li @ (0.5 * (K + K.T)) @ Li.T
    w2, V = np.linalg.eigh(A)
    if w2[0] <= 0.0:
        raise KinematicsError(
            f"statics: the equilibrium is not stable (lowest stiffness eigenvalue {w2[0]:.3g})"
        )
    return np.sqrt(w2), Li.T @ V


def eigenfrequencies_hz(stiffness: ArrayLike, mass: ArrayLike) -> F64:
    """The platform's eigenfrequencies (Hz, ascending)."""
    w, _ = modes(stiffness, mass)
    return np.asarray(w / (2.0 * np.pi), dtype=np.float64)


__all__ = [
    "GRAVITY_M_S2",
    "CableModel",
    "Statics",
    "catenary_span",
    "eigenfrequencies_hz",
    "equilibrium",
    "mass_matrix",
    "modes",
    "platform_wrench",
]
