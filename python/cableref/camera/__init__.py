"""Camera frame sources with newest-frame semantics (paper section 4.1).

- :class:`Frame`, :class:`FrameSource`: the interface every source implements (also the simulated
  camera of ``cableref.sim``);
- :class:`MjpegSource`: MJPEG over HTTP, reconnecting, bounded memory, credentials kept secret;
- :class:`VideoCaptureSource`: OpenCV capture (devices, files, RTSP) with a grab thread;
- :class:`FolderSource`: recorded sessions (image files);
- :class:`MjpegServer` (``cableref.camera.server``): serves any source as MJPEG over HTTP;
- :func:`open_source`: pick one of the above from a string.
"""

from __future__ import annotations

import os
from pathlib import Path

from cableref.camera.base import (
    EndOfStream,
    Frame,
    FrameSource,
    ImageArray,
    NewestFrameSlot,
    decode_image,
    encode_jpeg,
    redact_text,
    redact_url,
)
from cableref.camera.capture import IMAGE_SUFFIXES, FolderSource, VideoCaptureSource
from cableref.camera.mjpeg import MjpegSource, MultipartParser
from cableref.camera.server import MjpegServer


def open_source(spec: str | int | os.PathLike[str], *, timeout: float = 5.0) -> FrameSource:
    """Open a frame source from a string, as the CLI and cell configs give it.

    ``http(s)://...`` -> :class:`MjpegSource`; a device index (``0``), ``rtsp://...`` or another
    URL, or a video file -> :class:`VideoCaptureSource`; a directory, a glob (``*``, ``?``, ``[``)
    or an image file -> :class:`FolderSource`.
    """
    if isinstance(spec, int):
        return VideoCaptureSource(spec, timeout=timeout)
    text = os.fspath(spec)
    low = text.lower()
    if low.startswith(("http://", "https://")):
        return MjpegSource(text, timeout=timeout)
    if "://" in text or text.strip().isdigit():
        return VideoCaptureSource(text, timeout=timeout)
    if (
        os.path.isdir(text)
        or any(c in text for c in "*?[")
        or (Path(text).suffix.lower() in IMAGE_SUFFIXES)
    ):
        return FolderSource(text)
    return VideoCaptureSource(text, timeout=timeout)


__all__ = [
    "EndOfStream",
    "FolderSource",
    "Frame",
    "FrameSource",
    "ImageArray",
    "MjpegServer",
    "MjpegSource",
    "MultipartParser",
    "NewestFrameSlot",
    "VideoCaptureSource",
    "decode_image",
    "encode_jpeg",
    "open_source",
    "redact_text",
    "redact_url",
]
