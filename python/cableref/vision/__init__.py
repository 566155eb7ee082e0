"""Vision: patterns, camera calibration, the pose sensors (the :class:`PoseSource` protocol, the
PnP board sensor and the scene sensor) and the measurement filters."""

from cableref.vision._image import load_gray
from cableref.vision.calibrate import CalibrationResult, calibrate
from cableref.vision.camera_model import Camera
from cableref.vision.filters import (
    PoseEstimate,
    WMAFilter,
    aggregate,
    mean_pose,
    mean_rotation,
    procedure_pose,
    wma,
)
from cableref.vision.measurement import PoseMeasurement
from cableref.vision.pattern import Corners, Pattern
from cableref.vision.pose import PoseSensor, solve_pose
from cableref.vision.scene import ReferenceRecorder, SceneReference, SceneSensor
from cableref.vision.sensor import PoseSource, make_sensor

__all__ = [
    "CalibrationResult",
    "Camera",
    "Corners",
    "Pattern",
    "PoseEstimate",
    "PoseMeasurement",
    "PoseSensor",
    "PoseSource",
    "ReferenceRecorder",
    "SceneReference",
    "SceneSensor",
    "WMAFilter",
    "aggregate",
    "calibrate",
    "load_gray",
    "make_sensor",
    "mean_pose",
    "mean_rotation",
    "procedure_pose",
    "solve_pose",
    "wma",
]
