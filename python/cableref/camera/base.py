"""Frames and the :class:`FrameSource` protocol that every camera of cableref implements.

A frame source hands out the *newest* image it has, never a queue of old ones: the referencing
procedure wants to see where the platform is now, and a consumer that is slower than the camera
must not fall behind (a reader that queues frames of a 30 fps camera and takes 100 ms per frame is
seconds late after a minute).

Clocks
------
The protocol itself knows no wall clock. ``latest(timeout)`` waits at most ``timeout`` seconds *of
the source's own clock*, and ``Frame.received`` is a reading of that same clock. The sources in
this package (``MjpegSource``, ``VideoCaptureSource``, ``FolderSource``) use ``time.monotonic()``;
a simulated camera may use a virtual clock instead, and its ``latest`` may advance that clock
(render the next frame) rather than sleep. Code that consumes frames should therefore compare
``received`` values with each other or with the same source's clock, never with
``time.monotonic()`` directly, unless it knows the source is a real one.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, Protocol, Self, runtime_checkable

import cv2
import numpy as np
import numpy.typing as npt

from cableref.base.errors import CameraError

ImageArray = npt.NDArray[np.uint8]
"""A decoded image: ``uint8``, shape ``(H, W, 3)`` (BGR) or ``(H, W)`` (grayscale)."""


class EndOfStream(CameraError):
    """A finite source (a recorded session) has no more frames."""


class Frame:
    """One decoded camera image (immutable).

    Attributes:
        image: the decoded image, always **BGR**, ``uint8``, shape ``(H, W, 3)`` (OpenCV's order).
            Use :attr:`gray` for a grayscale view (computed once, then cached). A frame made by
            :meth:`from_jpeg_gray` decodes its BGR image only when it is first asked for.
        seq: sequence number, strictly increasing over the frames one source produced (gaps mean
            frames that arrived but were superseded before anyone asked for them).
        received: when the frame was complete, on the source's clock (``time.monotonic()`` for the
            real sources; see the module docs).
        jpeg: the encoded bytes as they came from the camera, when there were any (MJPEG, JPEG
            files), else ``None``.
        captured: when the camera says it took the image, on the *camera's* clock, if it says so
            (MJPEG ``X-Timestamp`` part header, Unix seconds), else ``None``.
    """

    __slots__ = ("_bgr", "_gray", "_region", "_size", "captured", "jpeg", "received", "seq")

    seq: int
    received: float
    jpeg: bytes | None
    captured: float | None
    _bgr: list[ImageArray]  # one entry once decoded (a list: the frame is immutable)
    _gray: list[ImageArray]
    #: a grey decode of part of the image only (:meth:`from_jpeg_region`): the array and the
    #: rectangle ``(x0, y0, x1, y1)`` it covers
    _region: tuple[ImageArray, tuple[int, int, int, int]] | None
    _size: tuple[int, int]

    def __init__(
        self,
        image: ImageArray,
        seq: int,
        received: float,
        jpeg: bytes | None = None,
        captured: float | None = None,
    ) -> None:
        if not isinstance(image, np.ndarray):
            raise CameraError(f"Frame.image: expected a numpy array, got {type(image).__name__}")
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise CameraError(
                f"Frame.image: expected a BGR uint8 array of shape (H, W, 3), got dtype "
                f"{image.dtype} shape {image.shape} (use Frame.from_gray for grayscale images)"
            )
        if image.shape[0] == 0 or image.shape[1] == 0:
            raise CameraError(f"Frame.image: empty image of shape {image.shape}")
        self._init(seq, received, jpeg, captured, bgr=[image], gray=[])

    def _init(
        self,
        seq: int,
        received: float,
        jpeg: bytes | None,
        captured: float | None,
        *,
        bgr: list[ImageArray],
        gray: list[ImageArray],
        region: tuple[ImageArray, tuple[int, int, int, int]] | None = None,
        size: tuple[int, int] | None = None,
    ) -> None:
        if size is None:
            h, w = (gray or bgr)[0].shape[:2]
            size = (int(w), int(h))
        for name, value in (
            ("seq", seq),
            ("received", received),
            ("jpeg", jpeg),
            ("captured", captured),
            ("_bgr", bgr),
            ("_gray", gray),
            ("_region", region),
            ("_size", size),
        ):
            object.__setattr__(self, name, value)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"Frame is immutable: cannot set {name!r}")

    @classmethod
    def from_gray(
        cls,
        gray: ImageArray,
        seq: int,
        received: float,
        jpeg: bytes | None = None,
        captured: float | None = None,
    ) -> Frame:
        """Build a frame from a grayscale ``(H, W)`` uint8 image (the gray view is kept as is)."""
        _check_gray(gray, "Frame.from_gray")
        bgr: ImageArray = np.asarray(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
        frame = cls(bgr, seq, received, jpeg, captured)
        frame._gray.append(gray)
        return frame

    @classmethod
    def from_jpeg_gray(
        cls,
        gray: ImageArray,
        jpeg: bytes,
        seq: int,
        received: float,
        captured: float | None = None,
    ) -> Frame:
        """A frame decoded in grayscale only (what the pose sensor needs: about half the work of
        a colour decode); its BGR :attr:`image` is decoded from ``jpeg`` on first use."""
        _check_gray(gray, "Frame.from_jpeg_gray")
        frame = cls.__new__(cls)
        frame._init(seq, received, jpeg, captured, bgr=[], gray=[gray])
        return frame

    @classmethod
    def from_jpeg_region(
        cls,
        band: ImageArray,
        rect: tuple[int, int, int, int],
        size: tuple[int, int],
        jpeg: bytes,
        seq: int,
        received: float,
        captured: float | None = None,
    ) -> Frame:
        """A frame of which only the rectangle ``rect = (x0, y0, x1, y1)`` of its ``size = (W, H)``
        image was decoded, in grey (``band``: the rows ``y0..y1`` at full width, valid in the
        columns ``x0..x1``), as ``_core.decode_gray_region`` gives it. :meth:`gray_within` reads
        that rectangle; :attr:`gray` and :attr:`image` decode the whole ``jpeg`` on first use."""
        x0, y0, x1, y1 = (int(v) for v in rect)
        w, h = (int(v) for v in size)
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h) or band.shape != (y1 - y0, w):
            raise CameraError(
                f"Frame.from_jpeg_region: rect {rect} and band of shape {band.shape} do not fit "
                f"a {w}x{h} image"
            )
        frame = cls.__new__(cls)
        frame._init(
            seq,
            received,
            jpeg,
            captured,
            bgr=[],
            gray=[],
            region=(band[:, x0:x1], (x0, y0, x1, y1)),
            size=(w, h),
        )
        return frame

    @property
    def image(self) -> ImageArray:
        """The image as BGR ``(H, W, 3)`` uint8 (decoded on first use for a gray-decoded frame)."""
        if not self._bgr:
            img = None
            if self.jpeg is not None:
                img = cv2.imdecode(np.frombuffer(self.jpeg, np.uint8), cv2.IMREAD_COLOR)
            if img is None or img.shape[:2] != (self.height, self.width):
                img = cv2.cvtColor(self.gray, cv2.COLOR_GRAY2BGR)
            self._bgr.append(np.ascontiguousarray(img, dtype=np.uint8))
        return self._bgr[0]

    @property
    def gray(self) -> ImageArray:
        """The image as grayscale ``(H, W)`` uint8 (converted or decoded on first use, then
        cached)."""
        if not self._gray:
            if self._bgr:
                gray = cv2.cvtColor(self._bgr[0], cv2.COLOR_BGR2GRAY)
            else:  # a region-decoded frame: the whole luma now
                assert self.jpeg is not None
                gray = decode_gray_image(self.jpeg, f"frame {self.seq}")
                if gray.shape != (self.height, self.width):
                    raise CameraError(
                        f"frame {self.seq}: the JPEG is {gray.shape[1]}x{gray.shape[0]} px, "
                        f"its region decode said {self.width}x{self.height}"
                    )
            self._gray.append(np.asarray(gray, dtype=np.uint8))
        return self._gray[0]

    @property
    def region(self) -> tuple[int, int, int, int] | None:
        """The rectangle ``(x0, y0, x1, y1)`` that a region decode covered, or None for a frame
        decoded whole."""
        return None if self._region is None else self._region[1]

    def gray_within(self, rect: tuple[int, int, int, int]) -> tuple[ImageArray, tuple[int, int]]:
        """A grey view covering ``rect = (x0, y0, x1, y1)`` clipped to the image, and the pixel
        position of its top-left corner: from the region decode when it covers the rectangle
        (without decoding the rest), else from :attr:`gray`."""
        x0, y0 = max(0, int(rect[0])), max(0, int(rect[1]))
        x1, y1 = min(self.width, int(rect[2])), min(self.height, int(rect[3]))
        if not self._gray and self._region is not None:
            band, (rx0, ry0, rx1, ry1) = self._region
            if rx0 <= x0 and ry0 <= y0 and x1 <= rx1 and y1 <= ry1:
                return band[y0 - ry0 : y1 - ry0, x0 - rx0 : x1 - rx0], (x0, y0)
        return self.gray[y0:y1, x0:x1], (x0, y0)

    @property
    def width(self) -> int:
        return self._size[0]

    @property
    def height(self) -> int:
        return self._size[1]

    def __repr__(self) -> str:
        jpeg = "None" if self.jpeg is None else f"<{len(self.jpeg)} bytes>"
        return (
            f"Frame(seq={self.seq}, size={self.width}x{self.height}, "
            f"received={self.received:.6f}, jpeg={jpeg}, captured={self.captured})"
        )


def _check_gray(gray: object, what: str) -> None:
    if not isinstance(gray, np.ndarray) or gray.dtype != np.uint8 or gray.ndim != 2:
        shape = getattr(gray, "shape", None)
        raise CameraError(f"{what}: expected a uint8 (H, W) array, got shape {shape}")
    if gray.shape[0] == 0 or gray.shape[1] == 0:
        raise CameraError(f"{what}: empty image of shape {gray.shape}")


@runtime_checkable
class FrameSource(Protocol):
    """What the procedure, the CLI and the MJPEG server need from a camera.

    Implementations: :class:`~cableref.camera.mjpeg.MjpegSource`,
    :class:`~cableref.camera.capture.VideoCaptureSource`,
    :class:`~cableref.camera.capture.FolderSource` and the simulated camera of ``cableref.sim``.
    """

    def latest(self, timeout: float = 5.0) -> Frame:
        """Return the newest frame, which is newer than any frame this call returned before.

        Returns at once when such a frame is already there; otherwise waits for one at most
        ``timeout`` seconds of the source's clock (a simulated source may produce it instead of
        waiting). Raises :class:`CameraError` on timeout, naming the source and,
        when known, why no frame came (connection refused, authentication failed, ...);
        :class:`EndOfStream` when a finite source is exhausted.

        "Before" is per source, not per caller: give each source one consumer (two consumers
        would share out the frames); to feed several, serve it with ``MjpegServer``.
        """
        ...

    def stats(self) -> dict[str, Any]:
        """Counters as a JSON-able dict; at least ``fps`` (float) and ``frames`` (int).

        Network sources add ``reconnects``, ``dropped_parts`` and ``bytes``. Never contains
        credentials.
        """
        ...

    def close(self) -> None:
        """Stop background work and release the device; idempotent. ``latest`` then raises."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class SourceBase:
    """Context-manager boilerplate for frame sources (``with Source(...) as cam:``)."""

    def close(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def check_timeout(timeout: float) -> float:
    """Validate a ``latest`` timeout (finite, >= 0), naming it on error."""
    try:
        t = float(timeout)
    except (TypeError, ValueError) as exc:
        raise CameraError(f"timeout: expected a number of seconds, got {timeout!r}") from exc
    if not (t >= 0.0 and t < float("inf")):
        raise CameraError(f"timeout: expected a finite number of seconds >= 0, got {timeout!r}")
    return t


def decode_image(data: bytes, what: str = "image") -> ImageArray:
    """Decode JPEG/PNG/... bytes to a BGR uint8 image, raising CameraError naming ``what``.

    A JPEG must end with its end-of-image marker: a truncated JPEG is rejected rather than
    returned half grey (libjpeg would otherwise fill the missing rows).
    """
    check_complete(data, what)
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3 or img.shape[2] != 3:
        raise CameraError(f"{what}: not a decodable image ({len(data)} bytes)")
    return np.ascontiguousarray(img, dtype=np.uint8)


def decode_gray_image(data: bytes, what: str = "image") -> ImageArray:
    """Decode JPEG/PNG/... bytes to a grayscale ``(H, W)`` uint8 image (for a JPEG, libjpeg
    decodes the luma only), raising CameraError naming ``what``; the same checks as
    :func:`decode_image`."""
    check_complete(data, what)
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None or img.ndim != 2 or img.size == 0:
        raise CameraError(f"{what}: not a decodable image ({len(data)} bytes)")
    return np.ascontiguousarray(img, dtype=np.uint8)


def check_complete(data: bytes, what: str) -> None:
    """Raise CameraError naming ``what`` for bytes too short to be an image, or a JPEG without
    its end-of-image marker (a truncated part)."""
    if len(data) < 4:
        raise CameraError(f"{what}: {len(data)} bytes is not an image")
    if data[:2] == b"\xff\xd8" and not data.rstrip(b"\r\n\x00 ").endswith(b"\xff\xd9"):
        raise CameraError(f"{what}: truncated JPEG (no end-of-image marker)")


def encode_jpeg(image: ImageArray, quality: int = 90) -> bytes:
    """Encode a BGR ``(H, W, 3)`` or grayscale ``(H, W)`` uint8 image as JPEG bytes."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        shape = getattr(image, "shape", None)
        raise CameraError(f"image: expected a uint8 (H, W) or (H, W, 3) array, got shape {shape}")
    ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise CameraError(f"image: JPEG encoding failed for shape {image.shape}")
    return bytes(buf.tobytes())


class NewestFrameSlot:
    """A one-frame mailbox between a producer thread and ``latest()`` (real time only).

    The producer calls :meth:`publish` for every frame (the previous one is simply replaced, never
    queued); the consumer calls :meth:`wait_newer`, which returns a frame newer than the last one it
    returned. :meth:`fail` records a fatal error that ``wait_newer`` raises from then on.
    """

    def __init__(self, name: str) -> None:
        self._name = name
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._seq = 0
        self._returned_seq = 0
        self._superseded = 0
        self._frames = 0
        self._times: list[float] = []
        self._error: CameraError | None = None
        self._closed = False

    def publish(
        self,
        image: ImageArray,
        jpeg: bytes | None = None,
        captured: float | None = None,
        *,
        gray_only: bool = False,
        region: tuple[tuple[int, int, int, int], tuple[int, int]] | None = None,
    ) -> Frame:
        """Store a new frame (stamped with ``time.monotonic()``) and wake waiting consumers.

        ``gray_only``: ``image`` is the grayscale decode of ``jpeg``; the frame decodes its BGR
        image only if someone asks for it (:meth:`Frame.from_jpeg_gray`). ``region``:
        ``(rect, size)``, ``image`` is the band that a region decode of ``jpeg`` gave
        (:meth:`Frame.from_jpeg_region`)."""
        with self._cond:
            self._seq += 1
            now = time.monotonic()
            if region is not None and jpeg is not None:
                rect, size = region
                frame = Frame.from_jpeg_region(image, rect, size, jpeg, self._seq, now, captured)
            elif gray_only and jpeg is not None:
                frame = Frame.from_jpeg_gray(image, jpeg, self._seq, now, captured)
            else:
                frame = Frame(image, self._seq, now, jpeg, captured)
            if self._frame is not None and self._frame.seq > self._returned_seq:
                self._superseded += 1
            self._frame = frame
            self._frames += 1
            self._times.append(now)
            if len(self._times) > 120:
                del self._times[:60]
            self._cond.notify_all()
            return frame

    def fail(self, error: CameraError) -> None:
        """Record a fatal error; waiting and later ``wait_newer`` calls raise it."""
        with self._cond:
            self._error = error
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def peek(self) -> Frame | None:
        """The newest frame, without taking it: the next :meth:`wait_newer` still returns it
        (a second reader, such as the live view during a move, leaves the loop's frames alone)."""
        with self._cond:
            return self._frame

    def wait_newer(self, timeout: float, why: str | Callable[[], str] = "") -> Frame:
        """Return a frame newer than the last one returned, waiting up to ``timeout`` s.

        ``why`` (e.g. the last connection error, or a function returning it at timeout) is
        appended to the timeout message.
        """
        timeout = check_timeout(timeout)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                if self._closed:
                    raise CameraError(f"{self._name}: source is closed")
                frame = self._frame
                if frame is not None and frame.seq > self._returned_seq:
                    self._returned_seq = frame.seq
                    return frame
                if self._error is not None:
                    raise self._error
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    reason = why() if callable(why) else why
                    msg = f"{self._name}: no new frame within {timeout:g} s"
                    raise CameraError(msg + (f" ({reason})" if reason else ""))
                self._cond.wait(remaining)

    @property
    def error(self) -> CameraError | None:
        return self._error

    def last_frame(self) -> Frame | None:
        with self._cond:
            return self._frame

    def counters(self) -> dict[str, Any]:
        """``frames``, ``superseded`` (never handed out), ``fps`` over the last 2 s, size."""
        with self._cond:
            now = time.monotonic()
            recent = [t for t in self._times if t >= now - 2.0]
            span = recent[-1] - recent[0] if len(recent) >= 2 else 0.0
            fps = (len(recent) - 1) / span if span > 0.0 else 0.0
            frame = self._frame
            return {
                "frames": self._frames,
                "superseded": self._superseded,
                "fps": float(fps),
                "width": frame.width if frame is not None else None,
                "height": frame.height if frame is not None else None,
                "last_seq": self._seq,
            }


_SECRET_QUERY_KEYS = frozenset(
    {
        "auth",
        "key",
        "pass",
        "passwd",
        "password",
        "pwd",
        "secret",
        "sig",
        "signature",
        "token",
        "access_token",
        "user",
        "usr",
        "username",
        "login",
    }
)


def redact_url(url: str) -> str:
    """The URL with its userinfo and credential-like query values replaced by ``***``.

    ``http://admin:pw@cam/video?user=a&pwd=b&res=hd`` -> ``http://***@cam/video?user=***&pwd=***&res=hd``.
    Use it for every URL that goes into a log, an error, a repr or a report.
    """
    from urllib.parse import urlsplit, urlunsplit

    text = str(url)
    try:
        parts = urlsplit(text)
    except ValueError:
        return "<unparsable url>"
    netloc = parts.netloc
    if "@" in netloc:
        netloc = "***@" + netloc.rsplit("@", 1)[1]
    query = parts.query
    if query:
        items = []
        for item in query.split("&"):
            key, sep, _value = item.partition("=")
            if sep and key.lower() in _SECRET_QUERY_KEYS:
                items.append(f"{key}=***")
            else:
                items.append(item)
        query = "&".join(items)
    return urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))


_QUERY_SECRET_RE = re.compile(
    r"(?i)([?&](?:" + "|".join(sorted(_SECRET_QUERY_KEYS)) + r")=)[^&\s\"']*"
)
_USERINFO_RE = re.compile(r"(?i)(\b[a-z][a-z0-9+.-]*://)[^/@\s\"']+@")


def redact_text(text: str) -> str:
    """Redact URL userinfo and credential-like query values anywhere in a text (log lines)."""
    return _USERINFO_RE.sub(r"\1***@", _QUERY_SECRET_RE.sub(r"\1***", text))
