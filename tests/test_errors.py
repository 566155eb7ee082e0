"""The error hierarchy: input errors are ValueErrors, link and device failures are not."""

from __future__ import annotations

import pytest

import cableref as cr
from cableref.base import errors


@pytest.mark.parametrize(
    "cls",
    [
        errors.InputError,
        errors.ConfigError,
        errors.KinematicsError,
        errors.TrajectoryError,
        errors.VisionError,
    ],
)
def test_input_errors_are_value_errors(cls: type[Exception]) -> None:
    assert issubclass(cls, cr.CablerefError) and issubclass(cls, ValueError)


@pytest.mark.parametrize(
    "cls", [errors.DeviceError, errors.CameraError, errors.PlcError, errors.ProcedureError]
)
def test_device_and_safety_errors_are_not_value_errors(cls: type[Exception]) -> None:
    assert issubclass(cls, cr.CablerefError) and not issubclass(cls, ValueError)


def test_rust_core_raises_the_input_class(ipanema: cr.Robot) -> None:
    # The bindings map the core's input errors onto InputError (a ValueError).
    with pytest.raises(errors.InputError, match="pose"):
        ipanema.ik([0.0, 0.0])


def test_an_error_is_one_line_whatever_it_quotes() -> None:
    # a path with a newline in a cell file: the command line's one error line stays one line
    from cableref.base.errors import ConfigError

    e = ConfigError("cell.toml: /tmp/a\nb.toml: robot file not found\r")
    assert str(e) == "cell.toml: /tmp/a\\nb.toml: robot file not found\\r"
    assert e.args == ("cell.toml: /tmp/a\nb.toml: robot file not found\r",)  # kept as given
    assert str(ConfigError("température: 3 °C")) == "température: 3 °C"  # printable stays
