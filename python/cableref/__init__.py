"""cableref: vision-based look-and-move referencing for cable-driven parallel robots."""

from cableref.base.errors import (
    CablerefError,
    CameraError,
    ConfigError,
    DeviceError,
    InputError,
    KinematicsError,
    PlcError,
    ProcedureError,
    StorageError,
    TrajectoryError,
    VisionError,
)
from cableref.robot import FkSolution, IkDetails, Robot, rotation
from cableref.robot.trajectory import MotionLimits, Trajectory

__version__ = "0.1.0"

__all__ = [
    "CablerefError",
    "FkSolution",
    "IkDetails",
    "Robot",
    "CameraError",
    "ConfigError",
    "DeviceError",
    "InputError",
    "KinematicsError",
    "MotionLimits",
    "PlcError",
    "ProcedureError",
    "StorageError",
    "Trajectory",
    "TrajectoryError",
    "VisionError",
    "__version__",
    "rotation",
]
