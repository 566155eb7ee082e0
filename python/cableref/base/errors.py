"""The error hierarchy of cableref.

Every error cableref raises on purpose is a :class:`CablerefError`, whose message names the field,
cable or input at fault. Two kinds, told apart by class, never by message text:

- :class:`InputError` and its subclasses (config, kinematics, trajectory, vision): the input is
  wrong and the user can fix it. These are also ``ValueError`` s.
- :class:`DeviceError` (camera, PLC): a link or a device failed. Not a ``ValueError``: an
  ``except ValueError`` around input parsing must never swallow a lost camera or PLC.

:class:`ProcedureError` is a safety stop of the procedure itself. The Rust core's errors are
mapped onto these classes by the bindings (``cableref._core`` raises them directly).
"""

from __future__ import annotations


class CablerefError(Exception):
    """Base class of every error cableref raises on purpose.

    Its text is one line, whatever it quotes: a line break or another control character in a
    quoted path or value (a file name with a newline) is shown escaped (``\\n``), so that the
    command line's one error line stays one line and names what the user typed."""

    def __str__(self) -> str:
        return _one_line(super().__str__())


def _one_line(text: str) -> str:
    if text.isprintable():
        return text
    return "".join(
        c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text
    )


class InputError(CablerefError, ValueError):
    """Bad input a user can fix: a value, an option, a name; the message names it."""


class ConfigError(InputError):
    """A robot file, cell config or other input file is invalid; the message names the key."""


class KinematicsError(InputError):
    """A pose or a set of cable lengths has no valid kinematic solution (IK or FK)."""


class TrajectoryError(InputError):
    """A trajectory cannot be planned or leaves the cable length limits or the workspace."""


class VisionError(InputError):
    """An image, a pattern spec or a calibration is unusable."""


class DeviceError(CablerefError):
    """A link or a device failed (not the user's input)."""


class CameraError(DeviceError):
    """A frame source failed: no frame in time, a broken stream, an unreachable camera."""


class PlcError(DeviceError):
    """The PLC link failed or the PLC reported an error."""


class StorageError(CablerefError):
    """A record could not be written (disk full, permissions); the message says where the data
    went instead, so that nothing measured is lost."""


class ProcedureError(CablerefError):
    """The referencing procedure stopped for safety (limits, divergence, timeout, pattern lost)."""


__all__ = [
    "CablerefError",
    "CameraError",
    "ConfigError",
    "DeviceError",
    "InputError",
    "KinematicsError",
    "PlcError",
    "ProcedureError",
    "StorageError",
    "TrajectoryError",
    "VisionError",
]
