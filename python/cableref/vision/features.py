"""Image features for the scene sensor (:mod:`cableref.vision.scene`): OpenCV's detectors and
descriptors (ORB, SIFT), their matching norms, and the test for a repeated texture (a view whose
features have twins elsewhere in it would match one period off)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.domain import SceneFeatures
from cableref.base.errors import VisionError

F64 = NDArray[np.float64]

#: Features detected per frame (ORB, SIFT) and kept in a reference.
MAX_FEATURES = 1500


def feature_detector(kind: SceneFeatures) -> Any:
    """OpenCV's detector and descriptor of ``kind``."""
    if kind == "orb":
        return cv2.ORB_create(  # type: ignore[attr-defined]
            nfeatures=MAX_FEATURES, scaleFactor=1.2, nlevels=8, fastThreshold=12
        )
    if kind == "akaze":
        create = getattr(cv2, "AKAZE_create", None)
        if create is None:
            raise VisionError(
                f"scene features 'akaze': not in this OpenCV build ({cv2.__version__}; OpenCV 5 "
                "moved AKAZE to opencv-contrib); use 'orb' or 'sift'"
            )
        return create(threshold=0.0008)
    if kind == "sift":
        return cv2.SIFT_create(nfeatures=MAX_FEATURES)  # type: ignore[attr-defined]
    raise VisionError(f"scene features {kind!r}: not one of orb, akaze, sift")


def descriptor_norm(kind: SceneFeatures) -> int:
    return cv2.NORM_L2 if kind == "sift" else cv2.NORM_HAMMING


def _twin_distance(kind: SceneFeatures, descriptors: NDArray[Any]) -> float:
    """A descriptor distance below which two features are twins (the same texture twice)."""
    if kind == "sift":
        return 0.15 * float(np.median(np.linalg.norm(descriptors.astype(np.float64), axis=1)))
    return 0.08 * 8 * float(descriptors.shape[1])  # Hamming: 8 % of the bits


def detect_features(
    gray: NDArray[np.uint8], kind: SceneFeatures, detector: Any = None
) -> tuple[F64, NDArray[Any]]:
    """Keypoints ``(N, 2)`` px and descriptors ``(N, D)`` of one image."""
    det = detector if detector is not None else feature_detector(kind)
    kps, desc = det.detectAndCompute(gray, None)
    if desc is None or len(kps) == 0:
        return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
    pts = np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2)
    return pts, np.asarray(desc)


def twin_fraction(kind: SceneFeatures, keypoints: F64, descriptors: NDArray[Any]) -> float:
    """The fraction of features with a twin elsewhere in the same view (a descriptor nearer
    than :func:`_twin_distance`, more than 10 px away): about 0 for a natural texture, large for
    a repeated one."""
    n = len(keypoints)
    if n < 2:
        return 0.0
    bf = cv2.BFMatcher(descriptor_norm(kind))
    knn = bf.knnMatch(descriptors, descriptors, k=min(4, n))
    limit = _twin_distance(kind, descriptors)
    twins = 0
    for i, ms in enumerate(knn):
        for m in ms:
            if m.trainIdx == i:
                continue
            if np.linalg.norm(keypoints[m.trainIdx] - keypoints[i]) < 10.0:
                continue  # the same spot at another scale
            if m.distance < limit:
                twins += 1
            break
    return twins / n


__all__ = [
    "MAX_FEATURES",
    "descriptor_norm",
    "detect_features",
    "feature_detector",
    "twin_fraction",
]
