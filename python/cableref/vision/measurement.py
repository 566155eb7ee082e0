"""One pose measurement of a pattern frame in the camera frame (:class:`PoseMeasurement`), with
its covariance from the fit's Jacobian and residuals: what every pose sensor (the board's, the
scene's) gives for a frame."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.vision.camera_model import Camera


def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def left_jacobian_so3(phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Left Jacobian of SO(3): ``exp(phi + d) ~ exp(J_l(phi) d) exp(phi)``."""
    theta = float(np.linalg.norm(phi))
    k = skew(phi)
    if theta < 1e-8:
        return np.eye(3) + 0.5 * k
    J: NDArray[np.float64] = (
        np.eye(3)
        + (1.0 - np.cos(theta)) / theta**2 * k
        + (theta - np.sin(theta)) / theta**3 * (k @ k)
    )
    return J


def pose_matrix(rvec: NDArray[np.float64], tvec: NDArray[np.float64]) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


@dataclass(frozen=True)
class PoseMeasurement:
    """One pose of the pattern in the camera frame.

    ``T_cw`` maps pattern (board) coordinates to camera coordinates, metres. ``covariance`` is
    6 x 6 over ``(t_x, t_y, t_z, th_x, th_y, th_z)``: translation in m, then a small rotation
    ``th`` in rad of the pattern expressed in the camera frame (``R_true = exp([th]x) R``), from
    the PnP Jacobian and the residuals of this frame.
    """

    T_cw: NDArray[np.float64]
    rvec: NDArray[np.float64]
    tvec: NDArray[np.float64]
    reprojection_rms_px: float
    n_corners: int
    covariance: NDArray[np.float64]
    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]

    @property
    def R(self) -> NDArray[np.float64]:
        return self.T_cw[:3, :3]

    @property
    def t(self) -> NDArray[np.float64]:
        return self.T_cw[:3, 3]

    @property
    def std_mm(self) -> NDArray[np.float64]:
        return np.sqrt(np.diag(self.covariance)[:3]) * 1000.0

    @property
    def std_deg(self) -> NDArray[np.float64]:
        return np.degrees(np.sqrt(np.diag(self.covariance)[3:]))


def pose_measurement(
    camera: Camera,
    object_points: NDArray[np.float64],
    image_points: NDArray[np.float64],
    rvec: NDArray[np.float64],
    tvec: NDArray[np.float64],
) -> PoseMeasurement:
    """The pose ``rvec, tvec`` fitted to these correspondences, with its covariance from the
    fit's Jacobian and residuals (any planar or 3-D points: the board's corners, the scene's)."""
    obj, img = object_points, image_points
    k, d = camera.camera_matrix, camera.dist_coeffs
    rvec = np.asarray(rvec, dtype=np.float64).reshape(3)
    tvec = np.asarray(tvec, dtype=np.float64).reshape(3)
    proj, jac = cv2.projectPoints(obj, rvec, tvec, k, d)
    res = (proj.reshape(-1, 2) - img).reshape(-1)
    n = int(obj.shape[0])
    rms = float(np.sqrt(np.mean(res**2) * 2.0))  # per-corner distance RMS
    dof = max(2 * n - 6, 1)
    sigma2 = float(res @ res) / dof
    j = jac[:, :6]  # columns: rvec (3), tvec (3)
    try:
        cov_rt = sigma2 * np.linalg.inv(j.T @ j)
    except np.linalg.LinAlgError:
        cov_rt = np.full((6, 6), np.inf)
    # reorder to (t, r) and map d(rvec) to a small rotation in the camera frame
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    a[3:, :3] = left_jacobian_so3(rvec)
    cov = a @ cov_rt @ a.T
    return PoseMeasurement(
        T_cw=pose_matrix(rvec, tvec),
        rvec=rvec,
        tvec=tvec,
        reprojection_rms_px=rms,
        n_corners=n,
        covariance=0.5 * (cov + cov.T),
        image_points=img,
        object_points=obj,
    )
