"""Image loading and checking shared by the vision modules."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, TypeGuard

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import VisionError
from cableref.base.files import MAX_IMAGE_BYTES, read_input_bytes

GrayImage = NDArray[np.uint8]


class GrayFrame(Protocol):
    """What the vision code reads of a camera frame (:class:`cableref.camera.Frame`): its grey
    image, its size, and a grey view of a rectangle that may not need the whole image decoded."""

    @property
    def gray(self) -> GrayImage: ...

    @property
    def width(self) -> int: ...

    @property
    def height(self) -> int: ...

    def gray_within(self, rect: tuple[int, int, int, int]) -> tuple[GrayImage, tuple[int, int]]: ...


def is_gray_frame(obj: object) -> TypeGuard[GrayFrame]:
    """Whether ``obj`` is a camera frame. Looks at its class only: ``isinstance`` with a runtime
    protocol would read the ``gray`` property, which decodes a region-decoded frame whole."""
    return not isinstance(obj, np.ndarray) and callable(getattr(type(obj), "gray_within", None))


def as_gray(image: object, what: str = "image") -> GrayImage:
    """Return ``image`` as a 2-D uint8 grayscale array, or raise a VisionError naming ``what``.

    Accepts a 2-D array, or a 3-D array with 1, 3 (BGR) or 4 (BGRA) channels. uint16 and float
    images are refused rather than silently rescaled.
    """
    if is_gray_frame(image):
        image = image.gray
    if not isinstance(image, np.ndarray):
        raise VisionError(f"{what}: expected a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise VisionError(f"{what}: the image is empty (shape {image.shape})")
    if image.dtype != np.uint8:
        raise VisionError(f"{what}: expected an 8-bit image (uint8), got dtype {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return np.ascontiguousarray(image[:, :, 0])
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    raise VisionError(f"{what}: not an image array (shape {image.shape})")


def decode_gray(data: bytes, what: str = "image") -> GrayImage:
    """Decode encoded image bytes (JPEG, PNG, ...) to grayscale, or raise a VisionError."""
    if len(data) == 0:
        raise VisionError(f"{what}: the file is empty")
    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    if img is None or img.size == 0:
        raise VisionError(f"{what}: not an image (OpenCV cannot decode it)")
    return np.asarray(img, dtype=np.uint8)


def load_gray(path: str | Path) -> GrayImage:
    """Read an image file as grayscale; a missing file or a non-image is a VisionError."""
    p = Path(path)
    if not p.exists():
        raise VisionError(f"{p}: no such image file")
    data = read_input_bytes(p, "image file", max_bytes=MAX_IMAGE_BYTES, error=VisionError)
    return decode_gray(data, str(p))
