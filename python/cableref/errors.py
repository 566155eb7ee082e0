"""The error hierarchy of cableref.

Every error a user can provoke with bad input is a :class:`CablerefError` (a ``ValueError``), whose
message names the field, cable or input at fault. The Rust core's errors are mapped onto these
classes by the bindings (``cableref._core`` raises them directly).
"""

from __future__ import annotations


class CablerefError(ValueError):
    """Base class of every error cableref raises on purpose."""


class ConfigError(CablerefError):
    """A robot file, cell config or other input file is invalid; the message names the key."""


class KinematicsError(CablerefError):
    """A pose or a set of cable lengths has no valid kinematic solution (IK or FK)."""


class TrajectoryError(CablerefError):
    """A trajectory cannot be planned or leaves the cable length limits or the workspace."""


class VisionError(CablerefError):
    """An image, a pattern spec or a calibration is unusable."""


class CameraError(CablerefError):
    """A frame source failed: no frame in time, a broken stream, an unreachable camera."""


class PlcError(CablerefError):
    """The PLC link failed or the PLC reported an error."""


class ProcedureError(CablerefError):
    """The referencing procedure stopped for safety (limits, divergence, timeout, pattern lost)."""


__all__ = [
    "CablerefError",
    "CameraError",
    "ConfigError",
    "KinematicsError",
    "PlcError",
    "ProcedureError",
    "TrajectoryError",
    "VisionError",
]
