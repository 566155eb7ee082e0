"""Shared helpers of the vision tests (poses, cameras, data paths)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"
SAMPLES = DATA / "opencv-samples"
CHESS = SAMPLES / "chessboard"
CHARUCO = SAMPLES / "charuco"


def rot(axis: str, deg: float) -> np.ndarray:
    v = np.zeros(3)
    v["xyz".index(axis)] = np.radians(deg)
    return cv2.Rodrigues(v)[0]


def board_pose(
    tilt_x: float, tilt_y: float, roll: float, distance: float, centre: np.ndarray
) -> np.ndarray:
    """T_cw of a board whose point ``centre`` (board frame, m) lies on the optical axis at
    ``distance``, rolled about its normal, then tilted about the camera's x and y axes (deg)."""
    T = np.eye(4)
    T[:3, :3] = rot("x", tilt_x) @ rot("y", tilt_y) @ rot("z", roll)
    T[:3, 3] = np.array([0.0, 0.0, distance]) - T[:3, :3] @ centre
    return T


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(largest position component error in mm, rotation angle error in deg)."""
    dt = float(np.max(np.abs(T_est[:3, 3] - T_true[:3, 3]))) * 1000.0
    dR = T_est[:3, :3] @ T_true[:3, :3].T
    ang = float(np.degrees(np.linalg.norm(cv2.Rodrigues(dR)[0])))
    return dt, ang
