"""R_og without a laser tracker: small probe moves of the platform along the axes of H_O.

The procedure needs ``R_og`` (the orientation of the ground part G in H_O) only to express the
measured errors in H_O (paper eqs. 7 and 9). It can be measured with the robot itself. Translate
the commanded pose by ``d`` (in H_O, orientation unchanged); the origin of P' moves by ``d`` in H_O
and the measured ``c`` (the position of P' in G) moves by ``R_og^T d``:

- camera fixed (G = camera, P' = pattern): ``c = R_og^T (r + R_op p - g)``;
- camera on the platform (G = pattern, P' = camera): the same expression, with ``p`` the camera's
  offset on the platform and ``g`` the pattern's position.

Neither ``g`` nor ``p`` is needed: ``R_og`` is the rotation that best maps the observed
displacements of ``c`` (in G) onto the commanded ones (in H_O), an orthogonal Procrustes problem
solved by the SVD with ``det = +1`` (Kabsch). With ``rotate_probes`` the platform is also turned
by small angles about the axes of H_O; a rotation ``w`` (rotation vector in H_O) turns the measured
``R_gp`` by ``R_og^T w`` (``R_gp' R_gp^T = R_og^T exp(w) R_og``), which gives three more
correspondences that do not depend on any lever arm.

What this cannot see: the true platform follows a commanded move with the model's errors (a few
per mille). Their symmetric part shows up in the residuals (and so in ``spread_deg``); a part that
looks like a rotation does not, and biases the estimate by about its size (a few hundredths to a
tenth of a degree), well below the procedure's tolerance to errors in ``R_og``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref import _core
from cableref.base.arrays import F64
from cableref.base.errors import CablerefError, InputError, ProcedureError
from cableref.procedure.controller import move_to
from cableref.procedure.log import RunLog
from cableref.procedure.measure import Measurement
from cableref.procedure.rig import Rig
from cableref.procedure.run import halting_on_error, measure
from cableref.robot.rotation import angle_between, euler_from_matrix, exp, log, matrix_from_euler

MAX_STEP_M = 0.05  # a probe is a small move: refuse anything larger
MAX_STEP_DEG = 5.0


@dataclass(frozen=True)
class RogEstimate:
    """The estimated ``R_og`` and how well the probe moves agree with it.

    ``probes`` holds, per translation probe, the commanded displacement in H_O and the observed
    displacement of ``c`` in G (m), against the measurement at the start pose of its repeat;
    ``rotation_probes`` likewise the commanded rotation vector in H_O and the observed one in G
    (rad). ``residual_mm`` is the RMS length of ``R_og c_obs - d_cmd`` over the translation
    probes; ``spread_deg`` a 1-sigma figure of the error of ``R_og`` (the RMS angle), the larger of
    the least-squares propagation of the residuals and, with ``repeats > 1``, the standard error
    of the per-repeat estimates. ``scale`` is the least-squares ratio of observed to commanded
    displacement lengths (1 for a well calibrated camera).
    """

    R_og: F64
    euler_deg: F64
    spread_deg: float
    probes: list[tuple[F64, F64]]
    residual_mm: float
    scale: float = 1.0
    repeats: int = 1
    step_m: float = 0.005
    rotation_probes: list[tuple[F64, F64]] = field(default_factory=list)
    residual_deg: float = 0.0
    elapsed_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "R_og": self.R_og.tolist(),
            "euler_deg": self.euler_deg.tolist(),
            "spread_deg": self.spread_deg,
            "residual_mm": self.residual_mm,
            "residual_deg": self.residual_deg,
            "scale": self.scale,
            "repeats": self.repeats,
            "step_m": self.step_m,
            "probes": [
                {"commanded_mm": (a * 1000).tolist(), "observed_mm": (b * 1000).tolist()}
                for a, b in self.probes
            ],
            "rotation_probes": [
                {
                    "commanded_deg": np.degrees(a).tolist(),
                    "observed_deg": np.degrees(b).tolist(),
                }
                for a, b in self.rotation_probes
            ],
            "elapsed_s": self.elapsed_s,
        }


def kabsch(observed: ArrayLike, commanded: ArrayLike, weights: ArrayLike | None = None) -> F64:
    """The rotation ``R`` (det +1) minimising ``sum w |R observed_i - commanded_i|^2``.

    ``observed`` and ``commanded`` are ``(N, 3)``; they are used as given (centre them first for
    point sets). Raises ``CablerefError`` when the vectors do not span at least a plane. The fit
    is the core's (the same as the jacobian strategy's refit of the R_og error).
    """
    b = np.ascontiguousarray(np.asarray(observed, dtype=np.float64).reshape(-1, 3))
    a = np.ascontiguousarray(np.asarray(commanded, dtype=np.float64).reshape(-1, 3))
    w = None if weights is None else np.ascontiguousarray(weights, dtype=np.float64).reshape(-1)
    return _core.kabsch(b, a, w)


def _skew(v: F64) -> F64:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _propagated_spread(a: F64, e: F64, n_params: int) -> float:
    """RMS angle (rad) of the rotation error from residuals ``e`` of vectors ``a`` (in H_O,
    normalised): ``cov = sigma^2 (sum [a]x^T [a]x)^-1``, ``sigma^2`` per component."""
    dof = 3 * len(a) - n_params
    if dof <= 0:
        return math.nan
    sigma2 = float(np.sum(e * e)) / dof
    J = sum((_skew(v).T @ _skew(v) for v in a), np.zeros((3, 3)))
    try:
        cov = sigma2 * np.linalg.inv(J)
    except np.linalg.LinAlgError:
        return math.nan
    return math.sqrt(max(float(np.trace(cov)), 0.0))


@dataclass
class _Group:
    """One repeat: commanded translations / rotations and what was measured there."""

    d_cmd: list[F64] = field(default_factory=list)
    c: list[F64] = field(default_factory=list)
    w_cmd: list[F64] = field(default_factory=list)
    w_obs: list[F64] = field(default_factory=list)


def _solve(groups: list[_Group], step_m: float, step_rad: float) -> tuple[F64, F64, F64, int]:
    """Kabsch over all groups; returns ``R``, the normalised commanded and observed vectors."""
    a_all, b_all = [], []
    n_params = 3
    for g in groups:
        # translation points, start included: centre each repeat on its own (drift between them)
        a = np.array(g.d_cmd) / step_m
        b = np.array(g.c) / step_m
        a_all.append(a - a.mean(axis=0))
        b_all.append(b - b.mean(axis=0))
        n_params += 3
        if g.w_cmd:
            a_all.append(np.array(g.w_cmd) / step_rad)
            b_all.append(np.array(g.w_obs) / step_rad)
    A, B = np.vstack(a_all), np.vstack(b_all)
    return kabsch(B, A), A, B, n_params


def _measure(rig: Rig) -> Measurement:
    rig.clock.sleep(rig.proc.settle_s)
    return measure(rig)


def _probe_repeat(
    go: Callable[[F64, str], None],
    start: F64,
    step_m: float,
    step_rad: float,
    rotate_probes: bool,
    measure: Callable[[], Measurement],
) -> _Group:
    """One repeat: the start measurement, six translation probes, optionally six rotations.

    Every probe starts from the previous one (fewer moves); the start measurement is taken at the
    start pose, after returning there from the previous repeat."""
    g = _Group()
    go(start, "back to the start pose")  # a no-op for the first repeat
    m0 = measure()
    g.d_cmd.append(np.zeros(3))
    g.c.append(m0.c)
    for axis in range(3):
        for sign in (1.0, -1.0):
            d = np.zeros(3)
            d[axis] = sign * step_m
            go(np.r_[start[:3] + d, start[3:]], f"{'+-'[sign < 0]}{'xyz'[axis]}")
            g.d_cmd.append(d)
            g.c.append(measure().c)
    if rotate_probes:
        R_start = matrix_from_euler(start[3:])
        for axis in range(3):
            for sign in (1.0, -1.0):
                w = np.zeros(3)
                w[axis] = sign * step_rad
                R = exp(w) @ R_start
                go(np.r_[start[:3], euler_from_matrix(R)], f"{'+-'[sign < 0]}r{'xyz'[axis]}")
                g.w_cmd.append(w)
                g.w_obs.append(log(measure().R_gp @ m0.R_gp.T))
    return g


def _check_probe_args(step_m: object, repeats: object, step_deg: object) -> None:
    if isinstance(step_m, bool) or not isinstance(step_m, int | float):
        raise InputError(f"step_m: must be a number, got {step_m!r}")
    if not (math.isfinite(step_m) and 0 < step_m <= MAX_STEP_M):
        raise InputError(f"step_m: must be > 0 and <= {MAX_STEP_M} m, got {step_m}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise InputError(f"repeats: must be an integer >= 1, got {repeats!r}")
    if isinstance(step_deg, bool) or not isinstance(step_deg, int | float):
        raise InputError(f"step_deg: must be a number, got {step_deg!r}")
    if not (math.isfinite(step_deg) and 0 < step_deg <= MAX_STEP_DEG):
        raise InputError(f"step_deg: must be > 0 and <= {MAX_STEP_DEG} deg, got {step_deg}")


def _fit(
    groups: list[_Group], step_m: float, step_rad: float, rotate_probes: bool
) -> tuple[F64, float, float, float, float]:
    """The Kabsch fit of the probes' responses: ``R_og``, the translation and rotation
    residuals (mm, rad), the observed scale and the spread of ``R_og`` (rad); ProcedureError
    when they do not fit a rotation."""
    R_og, A, B, n_params = _solve(groups, step_m, step_rad)
    E = B @ R_og.T - A  # residuals in H_O, in steps
    n_t = 1 + 6  # translation points per repeat, start included
    mask = np.zeros(len(A), dtype=bool)
    k = 0
    for g in groups:
        mask[k : k + n_t] = True
        k += n_t + len(g.w_cmd)
    residual_mm = float(np.sqrt(np.mean(np.sum(E[mask] ** 2, axis=1)))) * step_m * 1000.0
    residual_rad = (
        float(np.sqrt(np.mean(np.sum(E[~mask] ** 2, axis=1)))) * step_rad if rotate_probes else 0.0
    )
    BR = B @ R_og.T
    scale = float(np.sum(A[mask] * BR[mask]) / np.sum(A[mask] * A[mask]))
    spread = _propagated_spread(A, E, n_params)
    if len(groups) > 1:
        each = [_solve([g], step_m, step_rad)[0] for g in groups]
        ang = np.array([angle_between(R, R_og) for R in each])
        spread = max(spread, float(np.sqrt(np.sum(ang**2) / (len(groups) - 1) / len(groups))))
    if residual_mm > 1000.0 * step_m / 3.0:
        raise ProcedureError(
            f"R_og probes do not fit a rotation: residual {residual_mm:.2f} mm for steps of "
            f"{1000.0 * step_m:.1f} mm (wrong mounting, pattern lost, or the platform did not move)"
        )
    if not 0.8 < scale < 1.25:
        raise ProcedureError(
            f"R_og probes: observed displacements are {scale:.2f} times the commanded ones "
            "(camera calibration or pattern size wrong?)"
        )
    return R_og, residual_mm, residual_rad, scale, spread


def estimate_rog(
    rig: Rig,
    *,
    step_m: float = 0.005,
    repeats: int = 1,
    rotate_probes: bool = False,
    step_deg: float = 0.5,
    log: RunLog | None = None,
) -> RogEstimate:
    """Estimate ``R_og`` from probe moves of ``rig`` about the current commanded pose.

    Per repeat: measure at the start pose, then translate the commanded pose by ``+-step_m``
    along x, y and z of H_O (and, with ``rotate_probes``, turn it by ``+-step_deg`` about the same
    axes), each a checked septic move, settle (``proc.settle_s``) and measure (``proc.window_s``).
    The platform goes back to the start pose at the end, also when a probe fails. Raises
    ``CablerefError`` on bad input and ``ProcedureError`` when the probes do not fit a rotation
    (observed displacements off by more than a third of a step, or scaled by more than 20 %).
    An exception during the probes (Ctrl-C, SIGTERM, a lost link) halts the controller; with
    ``log`` the run's ``end`` record (phase ``rog_estimate``) says so and how the halt went.
    """
    _check_probe_args(step_m, repeats, step_deg)
    controller, clock, proc, limits = rig.controller, rig.clock, rig.proc, rig.limits
    step_m = float(step_m)
    step_rad = math.radians(step_deg)
    t0 = clock.now()
    start = controller.commanded_pose()

    def measure() -> Measurement:
        return _measure(rig)

    def go(pose: F64, what: str) -> None:
        if np.allclose(controller.commanded_pose(), pose, rtol=0.0, atol=1e-12):
            return
        try:
            move_to(controller, pose, limits=limits, min_duration=proc.min_move_s)
        except CablerefError as exc:
            raise ProcedureError(f"R_og probe {what}: {exc}") from exc

    groups: list[_Group] = []
    # one halt for any exception, its outcome in the end record (a halt here and another one in
    # the caller would record the second's "not_needed")
    with halting_on_error(controller, log, clock=clock, phase="rog_estimate"):
        try:
            for _ in range(repeats):
                groups.append(_probe_repeat(go, start, step_m, step_rad, rotate_probes, measure))
        except CablerefError:
            try:
                go(start, "return to the start pose")
            except CablerefError:
                controller.halt()
            raise
        go(start, "return to the start pose")

    R_og, residual_mm, residual_rad, scale, spread = _fit(groups, step_m, step_rad, rotate_probes)
    probes = [(d, c - g.c[0]) for g in groups for d, c in zip(g.d_cmd[1:], g.c[1:], strict=True)]
    rprobes = [(a, b) for g in groups for a, b in zip(g.w_cmd, g.w_obs, strict=True)]
    return RogEstimate(
        R_og=R_og,
        euler_deg=np.degrees(euler_from_matrix(R_og)),
        spread_deg=math.degrees(spread),
        probes=probes,
        residual_mm=residual_mm,
        scale=scale,
        repeats=repeats,
        step_m=step_m,
        rotation_probes=rprobes,
        residual_deg=math.degrees(residual_rad),
        elapsed_s=clock.now() - t0,
    )
