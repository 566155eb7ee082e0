"""cableref: vision-based look-and-move referencing for cable-driven parallel robots."""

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

__version__ = "0.1.0"

__all__ = [
    "CablerefError",
    "CameraError",
    "ConfigError",
    "KinematicsError",
    "PlcError",
    "ProcedureError",
    "TrajectoryError",
    "VisionError",
    "__version__",
]
