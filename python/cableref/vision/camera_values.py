"""Reading the numbers of a camera file, each check naming the key at fault (a
:class:`ConfigError`): shared by the readers of :mod:`cableref.vision.camera_files` and
:mod:`cableref.vision.camera_ros`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from cableref.base.errors import ConfigError

if TYPE_CHECKING:  # the model imports the readers; they build its class
    from cableref.vision.camera_model import Camera


def number(value: Any, key: str) -> float:
    # PyYAML (YAML 1.1) reads "1e-05" as a string; ROS and OpenCV both write such numbers
    if isinstance(value, bool):
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    if isinstance(value, int | float):
        v = float(value)
    elif isinstance(value, str):
        try:
            v = float(value)
        except ValueError:
            raise ConfigError(f"{key}: expected a number, got {value!r}") from None
    else:
        raise ConfigError(f"{key}: expected a number, got {type(value).__name__}")
    if not math.isfinite(v):
        raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    return v


def numbers(value: Any, key: str) -> list[float]:
    if not isinstance(value, list):
        raise ConfigError(f"{key}: expected a list of numbers, got {type(value).__name__}")
    return [number(v, f"{key}[{i}]") for i, v in enumerate(value)]


def whole(value: Any, key: str) -> int:
    v = number(value, key)
    if v != int(v) or v <= 0:
        raise ConfigError(f"{key}: expected a positive whole number, got {value!r}")
    return int(v)


def required(data: dict[str, Any], key: str) -> Any:
    if key not in data or data[key] is None:
        raise ConfigError(f"missing key {key!r}")
    return data[key]


def matrix(value: Any, key: str, sizes: tuple[int, ...] | None = None) -> list[float]:
    """The numbers of a ``{rows, cols, data}`` matrix (ROS or OpenCV) or of a plain list."""
    if isinstance(value, dict):
        if "data" not in value:
            raise ConfigError(f"{key}: missing key 'data' (expected rows, cols, data)")
        nums = numbers(value["data"], f"{key}.data")
        if "rows" in value or "cols" in value:
            rows = whole(value.get("rows"), f"{key}.rows")
            cols = whole(value.get("cols"), f"{key}.cols")
            if rows * cols != len(nums):
                raise ConfigError(
                    f"{key}: rows x cols is {rows}x{cols} = {rows * cols} but data has "
                    f"{len(nums)} numbers"
                )
    elif isinstance(value, list):
        nums = numbers(sum(value, []) if value and isinstance(value[0], list) else value, key)
    else:
        raise ConfigError(f"{key}: expected a matrix (rows, cols, data), got {value!r}")
    if sizes is not None and len(nums) not in sizes:
        want = " or ".join(str(s) for s in sizes)
        raise ConfigError(f"{key}: expected {want} numbers, got {len(nums)}")
    return nums


def build_camera(
    k: list[float], d: list[float], size: tuple[int, int], key_k: str, camera_type: type[Camera]
) -> Camera:
    try:
        return camera_type(np.reshape(k, (3, 3)), np.asarray(d), size)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("camera_matrix", key_k, 1)) from None
