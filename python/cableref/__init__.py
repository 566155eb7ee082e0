"""cableref: vision-based look-and-move referencing for cable-driven parallel robots."""

from cableref import rotation
from cableref.errors import (
    CablerefError,
    CameraError,
    ConfigError,
    KinematicsError,
    PlcError,
    ProcedureError,
    TrajectoryError,
    VisionError,
)
from cableref.robot import FkSolution, IkDetails, Robot

__version__ = "0.1.0"

__all__ = [
    "CablerefError",
    "FkSolution",
    "IkDetails",
    "Robot",
    "CameraError",
    "ConfigError",
    "KinematicsError",
    "PlcError",
    "ProcedureError",
    "TrajectoryError",
    "VisionError",
    "__version__",
    "rotation",
]
