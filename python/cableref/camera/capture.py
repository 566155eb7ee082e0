"""Frame sources on OpenCV's ``VideoCapture`` and on folders of recorded images.

:class:`VideoCaptureSource` wraps a camera device, a video file or a stream URL that OpenCV opens
(RTSP, HTTP MJPEG through FFmpeg, ...). OpenCV's capture queues frames and never reconnects by
itself, so a grab thread reads continuously, keeps only the newest frame, and re-opens the capture
with backoff when a read fails. A video *file* is paced at its own frame rate and loops: at its
end the capture is simply re-opened.

:class:`FolderSource` replays a recorded session, one image file per frame, in natural sorted
order of the file names (``f2.png`` before ``f10.png``; zero-padded names sort the same as plain
sorting). It never waits: each ``latest`` call returns the next file. At the end it raises
:class:`~cableref.camera.base.EndOfStream` (a ``CameraError``), or starts again with ``loop=True``
(``seq`` keeps increasing across loops).
"""

from __future__ import annotations

import glob as globmod
import os
import re
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cableref.base.errors import CameraError
from cableref.base.files import MAX_IMAGE_BYTES, read_input_bytes
from cableref.camera.base import (
    EndOfStream,
    Frame,
    NewestFrameSlot,
    SourceBase,
    check_timeout,
    decode_image,
    redact_url,
)

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"})


def _natural_key(path: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path)]


def _check_video_path(path: str, display: str) -> None:
    """A video file or a device node (``/dev/video0``): a FIFO or a socket is refused by name
    (OpenCV would block on it forever), like every file cableref reads."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError:
        raise CameraError(f"VideoCaptureSource: no such file or device {display!r}") from None
    if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode) or stat.S_ISDIR(mode):
        kind = (
            "a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "a folder"
        )
        raise CameraError(f"VideoCaptureSource: {display!r} is {kind}, not a video file or device")


class VideoCaptureSource(SourceBase):
    """A ``cv2.VideoCapture`` with a grab thread that keeps the newest frame.

    Args:
        device_or_url: a device index (``0`` or ``"0"``), a video file, or a URL OpenCV's FFmpeg
            backend opens (``rtsp://``, ``http://.../stream.mjpg``).
        timeout: open and read timeout given to FFmpeg (seconds), and the bound of ``close``.
        fps: pace reads at this rate; default: a file's own rate, otherwise as fast as frames come.
        reopen_delay: first backoff delay after a failure, doubled up to ``max_reopen_delay``.
    """

    def __init__(
        self,
        device_or_url: int | str | os.PathLike[str],
        *,
        timeout: float = 5.0,
        fps: float | None = None,
        reopen_delay: float = 0.2,
        max_reopen_delay: float = 5.0,
    ) -> None:
        spec: int | str
        if isinstance(device_or_url, int):
            spec = device_or_url
        else:
            text = os.fspath(device_or_url)
            spec = int(text) if text.strip().isdigit() else text
        self._spec = spec
        self._display = f"device {spec}" if isinstance(spec, int) else redact_url(spec)
        self._is_file = isinstance(spec, str) and "://" not in spec
        if self._is_file:
            _check_video_path(str(spec), self._display)
        if not (timeout > 0.0 and timeout < float("inf")):
            raise CameraError(f"timeout: expected a positive number of seconds, got {timeout!r}")
        if fps is not None and not (0.0 < fps <= 1000.0):
            raise CameraError(f"fps: expected a rate in (0, 1000], got {fps!r}")
        self._timeout = float(timeout)
        self._fps = fps
        self._reopen_delay = float(reopen_delay)
        self._max_reopen_delay = float(max_reopen_delay)
        self._slot = NewestFrameSlot(f"capture {self._display}")
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._opens = 0
        self._failures = 0
        self._last_error = ""
        self._thread = threading.Thread(
            target=self._run, name=f"VideoCaptureSource {self._display}", daemon=True
        )
        self._thread.start()

    def latest(self, timeout: float = 5.0) -> Frame:
        """The newest frame, newer than the last one returned; see ``FrameSource``."""
        return self._slot.wait_newer(timeout, self._why)

    def peek(self) -> Frame | None:
        """The newest frame without taking it (see :meth:`NewestFrameSlot.peek`); None before
        the first."""
        return self._slot.peek()

    def _why(self) -> str:
        with self._lock:
            return f"last error: {self._last_error}" if self._last_error else ""

    def stats(self) -> dict[str, Any]:
        """``fps``, ``frames``, ``superseded``, ``reopens``, ``failures``, size, ``last_error``."""
        s = self._slot.counters()
        with self._lock:
            s.update(
                {
                    "source": self._display,
                    "reopens": max(0, self._opens - 1),
                    "reconnects": max(0, self._opens - 1),
                    "failures": self._failures,
                    "last_error": self._last_error or None,
                }
            )
        return s

    def close(self) -> None:
        self._stop.set()
        self._slot.close()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=self._timeout + 2.0)

    def __repr__(self) -> str:
        return f"VideoCaptureSource({self._display!r})"

    def _open(self) -> cv2.VideoCapture:
        spec = self._spec
        ms = int(self._timeout * 1000)
        if isinstance(spec, int):
            cap = cv2.VideoCapture(spec)
        else:
            params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms]
            cap = cv2.VideoCapture(spec, cv2.CAP_FFMPEG, params)
            if not cap.isOpened() and self._is_file:
                cap = cv2.VideoCapture(spec)
        return cap

    def _fail(self, text: str) -> None:
        with self._lock:
            self._failures += 1
            self._last_error = text

    def _run(self) -> None:
        delay = self._reopen_delay
        while not self._stop.is_set():
            cap = self._open()
            if not cap.isOpened():
                cap.release()
                self._fail(f"cannot open {self._display}")
                self._stop.wait(delay)
                delay = min(delay * 2.0, self._max_reopen_delay)
                continue
            with self._lock:
                self._opens += 1
            period = 0.0
            if self._fps is not None:
                period = 1.0 / self._fps
            elif self._is_file:
                file_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
                period = 1.0 / file_fps if 0.5 <= file_fps <= 1000.0 else 1.0 / 30.0
            got = 0
            next_t = time.monotonic()
            try:
                while not self._stop.is_set():
                    ok, img = cap.read()
                    if not ok or img is None:
                        if not (self._is_file and got > 0):
                            self._fail(f"read failed on {self._display}")
                        break
                    got += 1
                    if img.ndim == 2:
                        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
                    elif img.shape[2] == 4:
                        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
                    self._slot.publish(np.ascontiguousarray(img, dtype=np.uint8))
                    delay = self._reopen_delay
                    if period:
                        next_t += period
                        wait = next_t - time.monotonic()
                        if wait < -period:
                            next_t = time.monotonic()
                        elif wait > 0:
                            self._stop.wait(wait)
            finally:
                cap.release()
            if got == 0:
                self._stop.wait(delay)
                delay = min(delay * 2.0, self._max_reopen_delay)


class FolderSource(SourceBase):
    """Replay image files matching a glob (or all images in a directory); see the module docs.

    Raises CameraError at construction when nothing matches; ``latest`` raises CameraError naming
    the file when one is not a decodable image, and :class:`EndOfStream` after the last file
    unless ``loop=True``.
    """

    def __init__(self, pattern: str | os.PathLike[str], *, loop: bool = False) -> None:
        text = os.fspath(pattern)
        self._pattern = text
        if os.path.isdir(text):
            paths = [str(p) for p in Path(text).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
        else:
            paths = [p for p in globmod.glob(text, recursive=True) if os.path.isfile(p)]
        if not paths:
            raise CameraError(f"FolderSource: no image files match {text!r}")
        self._paths = sorted(paths, key=_natural_key)
        self._loop = loop
        self._index = 0
        self._seq = 0
        self._loops = 0
        self._closed = False
        self._lock = threading.Lock()
        self._times: list[float] = []

    @property
    def paths(self) -> list[str]:
        """The files, in replay order."""
        return list(self._paths)

    def __len__(self) -> int:
        return len(self._paths)

    def latest(self, timeout: float = 5.0) -> Frame:
        """The next file's frame (never waits; ``timeout`` is only validated)."""
        check_timeout(timeout)
        with self._lock:
            if self._closed:
                raise CameraError(f"FolderSource {self._pattern!r}: source is closed")
            if self._index >= len(self._paths):
                if not self._loop:
                    raise EndOfStream(
                        f"FolderSource {self._pattern!r}: end of recording after "
                        f"{len(self._paths)} frames"
                    )
                self._index = 0
                self._loops += 1
            path = self._paths[self._index]
            self._index += 1
            data = read_input_bytes(
                path, "frame file", max_bytes=MAX_IMAGE_BYTES, error=CameraError
            )
            image = decode_image(data, f"FolderSource: {path}")
            self._seq += 1
            now = time.monotonic()
            self._times = [*self._times[-59:], now]
            is_jpeg = data[:2] == b"\xff\xd8"
            return Frame(image, self._seq, now, data if is_jpeg else None, None)

    def stats(self) -> dict[str, Any]:
        """``frames`` returned, ``files``, ``index`` of the next file, ``loops``, ``fps``."""
        with self._lock:
            t = self._times
            fps = (len(t) - 1) / (t[-1] - t[0]) if len(t) >= 2 and t[-1] > t[0] else 0.0
            return {
                "frames": self._seq,
                "files": len(self._paths),
                "index": self._index,
                "loops": self._loops,
                "fps": float(fps),
                "pattern": self._pattern,
            }

    def close(self) -> None:
        with self._lock:
            self._closed = True

    def __repr__(self) -> str:
        return f"FolderSource({self._pattern!r}, files={len(self._paths)}, loop={self._loop})"
