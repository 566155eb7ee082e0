"""The chessboard path on real images: OpenCV's own calibration views (``left01..left14``,
``examples/data/opencv-samples/chessboard/``) give a pose for every view that OpenCV's published
calibration of them (``left_intrinsics.yml``, its ``extrinsic_parameters``) gives, and the same
pose within a tolerance.

The board frames differ (cableref fixes its frame from the square colours, OpenCV's follows its
corner order), so the poses are compared by where they put the 54 corners in the camera frame
(each of cableref's against the nearest of OpenCV's) and by the board's normal."""

from __future__ import annotations

import glob

import cv2
import numpy as np
import pytest

from _vision_common import CHESS
from cableref.vision import Camera, PoseSensor, load_gray

LEFT = sorted(glob.glob(str(CHESS / "left*.jpg")))  # the published extrinsics' order


def _published() -> tuple[Camera, np.ndarray]:
    path = CHESS / "left_intrinsics.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    ext = np.asarray(fs.getNode("extrinsic_parameters").mat(), np.float64)
    fs.release()
    return Camera.from_file(path), ext


@pytest.mark.parametrize(
    ("window", "max_mm", "max_deg"),
    # the tutorial's 11 x 11 sub-pixel window (the published calibration's); the sensor's own
    # (left02 is the published calibration's outlier view, 1.18 px: the sensor's own window
    # fits it at 0.19 px and differs there by 1.0 mm, 0.56 deg; the others by 0.46 mm at most)
    [(11, 0.2, 0.1), (None, 1.2, 0.7)],
    ids=["window-11", "sensor-window"],
)
def test_every_published_view_gives_the_published_pose(
    window: int | None, max_mm: float, max_deg: float
) -> None:
    camera, ext = _published()
    assert len(LEFT) == len(ext) == 13
    jj, ii = np.mgrid[0:6, 0:9]
    grid = np.c_[ii.ravel(), jj.ravel(), np.zeros(54)] * 0.025  # OpenCV's object points
    sensor = PoseSensor(camera, "chessboard:9x6:25", tracking=False, subpix_window=window)
    worst_mm, worst_deg = 0.0, 0.0
    for path, e in zip(LEFT, ext, strict=True):
        pm = sensor.measure(load_gray(path))
        assert pm is not None, path
        R = cv2.Rodrigues(e[:3])[0]
        theirs = grid @ R.T + e[3:]
        ours = pm.object_points @ pm.R.T + pm.t
        assert len(ours) == 54
        d = np.linalg.norm(ours[:, None] - theirs[None], axis=2).min(axis=1)
        worst_mm = max(worst_mm, float(d.max()) * 1000.0)
        c = abs(float(R[:, 2] @ pm.R[:, 2]))
        worst_deg = max(worst_deg, float(np.degrees(np.arccos(min(1.0, c)))))
    assert worst_mm < max_mm and worst_deg < max_deg, (worst_mm, worst_deg)
