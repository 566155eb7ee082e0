"""A small MJPEG-over-HTTP server, for the simulated cell and for tests.

:class:`MjpegServer` serves frames from any :class:`~cableref.camera.base.FrameSource` or from a
callback, at a set rate, on ``127.0.0.1`` (port 0 picks a free port; read :attr:`MjpegServer.port`
or :attr:`MjpegServer.url` after start). One producer thread takes each frame and encodes it once;
every connected client gets the newest encoded frame (a slow client skips frames, it never queues
them). Endpoints:

- ``/stream.mjpg`` (also ``/``, ``/stream``, ``/video``): ``multipart/x-mixed-replace`` with one
  part per frame, each with ``Content-Type``, ``Content-Length``, ``X-Timestamp`` (Unix time when
  the frame was produced, as mjpg-streamer does) and ``X-Frame-Seq`` headers;
- ``/snapshot.jpg``: the newest frame as one ``image/jpeg`` response.

Optional basic auth (``auth=(user, password)``). ``delay`` holds each frame back for that many
seconds before clients see it (a slow wireless link); :meth:`MjpegServer.drop_clients` cuts every
open connection (a link drop). Use as a context manager::

    with MjpegServer(lambda seq: image, fps=30) as srv:
        with MjpegSource(srv.url) as cam:
            frame = cam.latest(timeout=2.0)
"""

from __future__ import annotations

import base64
import collections
import hmac
import logging
import socket
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import TracebackType
from typing import Any, Self

import numpy as np

from cableref.base.errors import CameraError
from cableref.camera.base import EndOfStream, FrameSource, ImageArray, encode_jpeg, redact_text

log = logging.getLogger("cableref.camera.server")

FrameCallback = Callable[[int], "ImageArray | bytes"]
"""``callback(seq) -> image or JPEG bytes``; ``seq`` counts 1, 2, ... One call per served frame."""

STREAM_PATHS = frozenset({"/", "/stream", "/stream.mjpg", "/video", "/video.mjpg", "/mjpeg"})
SNAPSHOT_PATH = "/snapshot.jpg"


class _Published:
    """The newest encoded frame, shared by the producer and every client handler."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.seq = 0
        self.jpeg = b""
        self.stamp = 0.0
        self.closed = False

    def put(self, seq: int, jpeg: bytes, stamp: float) -> None:
        with self.cond:
            self.seq, self.jpeg, self.stamp = seq, jpeg, stamp
            self.cond.notify_all()

    def wait_after(self, seq: int, timeout: float) -> tuple[int, bytes, float] | None:
        deadline = time.monotonic() + timeout
        with self.cond:
            while self.seq <= seq and not self.closed:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self.cond.wait(remaining)
            if self.closed:
                return None
            return self.seq, self.jpeg, self.stamp

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()


class _HttpServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    owner: MjpegServer


class _Handler(BaseHTTPRequestHandler):
    server: _HttpServer
    protocol_version = "HTTP/1.0"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        log.debug("%s %s", self.address_string(), redact_text(format % args))

    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        owner = self.server.owner
        path = self.path.split("?", 1)[0]
        if not owner._authorized(self.headers.get("Authorization")):
            self.send_response(401)
            self.send_header("WWW-Authenticate", 'Basic realm="cableref camera"')
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        if path == SNAPSHOT_PATH:
            got = owner._published.wait_after(0, 2.0)
            if got is None:
                self.send_error(503, "no frame yet")
                return
            _, jpeg, stamp = got
            self.send_response(200)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(jpeg)))
            if owner._stamps:
                self.send_header("X-Timestamp", f"{stamp:.6f}")
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            self.wfile.write(jpeg)
            return
        if path in STREAM_PATHS:
            self._stream(owner)
            return
        self.send_error(404, "try /stream.mjpg or /snapshot.jpg")

    def _stream(self, owner: MjpegServer) -> None:
        boundary = owner.boundary.encode("ascii")
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={owner.boundary}")
        self.send_header("Cache-Control", "no-cache, no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        owner._register(self.connection)
        try:
            seq = 0
            while not owner._stopping.is_set():
                got = owner._published.wait_after(seq, 0.5)
                if got is None:
                    continue
                seq, jpeg, stamp = got
                stamped = b"X-Timestamp: " + f"{stamp:.6f}".encode() + b"\r\n"
                head = (
                    b"--" + boundary + b"\r\n"
                    b"Content-Type: image/jpeg\r\n"
                    b"Content-Length: "
                    + str(len(jpeg)).encode()
                    + b"\r\n"
                    + (stamped if owner._stamps else b"")
                    + b"X-Frame-Seq: "
                    + str(seq).encode()
                    + b"\r\n\r\n"
                )
                self.wfile.write(head + jpeg + b"\r\n")
                self.wfile.flush()
        except OSError:
            pass  # the client went away or drop_clients() cut it
        finally:
            owner._unregister(self.connection)


class MjpegServer:
    """Serve frames as MJPEG over HTTP in background threads; see the module docs.

    Args:
        frames: a :class:`FrameSource` (its ``latest`` is called by the producer thread; its
            ``jpeg`` bytes are served as they are when present) or a callback
            ``callback(seq) -> image | bytes`` (BGR/gray uint8 array, or JPEG bytes) called once
            per frame with ``seq`` = 1, 2, ...
        fps: frames per second to produce; ``None`` means as fast as the source delivers (only
            with a FrameSource).
        host: interface to bind; the default ``127.0.0.1`` keeps it off the network.
        port: TCP port; 0 picks a free one.
        auth: ``(user, password)`` to require basic auth.
        quality: JPEG quality for frames that are not JPEG already.
        boundary: the multipart boundary token.
        delay: seconds each frame is held back before clients get it (simulated link latency).
        stamps: send each frame's ``X-Timestamp``; False leaves it out (a camera that gives no
            capture stamps, as most USB and IP cameras: the simulated camera with ``[sim]
            capture_stamps = false``).
    """

    def __init__(
        self,
        frames: FrameSource | FrameCallback,
        *,
        fps: float | None = 30.0,
        host: str = "127.0.0.1",
        port: int = 0,
        auth: tuple[str, str] | None = None,
        quality: int = 90,
        boundary: str = "cablerefframe",
        delay: float = 0.0,
        stamps: bool = True,
    ) -> None:
        if fps is not None and not (0.0 < fps <= 1000.0):
            raise CameraError(f"fps: expected a rate in (0, 1000], got {fps!r}")
        if fps is None and not isinstance(frames, FrameSource):
            raise CameraError("fps: a callback needs a frame rate (fps=None only for a source)")
        if not (0.0 <= delay <= 60.0):
            raise CameraError(f"delay: expected 0 to 60 s, got {delay!r}")
        if not boundary or not all(c.isalnum() or c in "-_." for c in boundary):
            raise CameraError(
                f"boundary: expected letters, digits, '-', '_' or '.', got {boundary!r}"
            )
        self._frames = frames
        self._fps = fps
        self._host = host
        self._requested_port = int(port)
        self._auth_header: str | None = None
        if auth is not None:
            token = base64.b64encode(f"{auth[0]}:{auth[1]}".encode()).decode("ascii")
            self._auth_header = "Basic " + token
        self._quality = int(quality)
        self.boundary = boundary
        self._delay = float(delay)
        self._stamps = bool(stamps)
        self._published = _Published()
        self._stopping = threading.Event()
        self._httpd: _HttpServer | None = None
        self._serve_thread: threading.Thread | None = None
        self._producer: threading.Thread | None = None
        self._conns: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._produced = 0
        self._errors = 0
        self._last_error: str | None = None
        self._clients_total = 0

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> Self:
        """Bind, start serving and producing; returns self. Raises CameraError if the bind fails."""
        if self._httpd is not None:
            return self
        try:
            httpd = _HttpServer((self._host, self._requested_port), _Handler)
        except OSError as exc:
            raise CameraError(
                f"MjpegServer: cannot bind {self._host}:{self._requested_port}: {exc}"
            ) from exc
        httpd.owner = self
        self._httpd = httpd
        self._requested_port = int(httpd.server_address[1])  # a restart binds the same port
        self._stopping.clear()
        self._serve_thread = threading.Thread(
            target=httpd.serve_forever,
            kwargs={"poll_interval": 0.1},
            daemon=True,
            name=f"MjpegServer :{self.port}",
        )
        self._producer = threading.Thread(
            target=self._produce, daemon=True, name=f"MjpegServer producer :{self.port}"
        )
        self._producer.start()
        self._serve_thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, cut open connections, join the threads (bounded); idempotent.

        A later :meth:`start` binds the same port again (clients see a camera that was away).
        """
        httpd = self._httpd
        if httpd is None:
            return
        self._stopping.set()
        self._published.close()
        httpd.shutdown()
        httpd.server_close()
        self.drop_clients()
        for t in (self._serve_thread, self._producer):
            if t is not None and t is not threading.current_thread():
                t.join(timeout=3.0)
        self._httpd = None
        # a later start() serves afresh
        self._published = _Published()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- addresses ---------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The bound TCP port (after start)."""
        if self._httpd is None:
            if self._requested_port:
                return self._requested_port
            raise CameraError("MjpegServer: not started, no port bound yet")
        return int(self._httpd.server_address[1])

    @property
    def base_url(self) -> str:
        return f"http://{self._host}:{self.port}"

    @property
    def url(self) -> str:
        """The stream URL, ``http://127.0.0.1:PORT/stream.mjpg`` (no credentials in it)."""
        return self.base_url + "/stream.mjpg"

    @property
    def snapshot_url(self) -> str:
        return self.base_url + SNAPSHOT_PATH

    # -- control and state -------------------------------------------------------------------

    def drop_clients(self) -> int:
        """Cut every open stream connection (the clients see the link drop); returns how many."""
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        return len(conns)

    def stats(self) -> dict[str, Any]:
        """``frames`` produced, ``clients`` connected now, ``clients_total``, ``errors``."""
        with self._lock:
            return {
                "frames": self._produced,
                "clients": len(self._conns),
                "clients_total": self._clients_total,
                "errors": self._errors,
                "last_error": self._last_error,
                "fps": self._fps,
            }

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._conns)

    # -- internals ---------------------------------------------------------------------------

    def _authorized(self, header: str | None) -> bool:
        if self._auth_header is None:
            return True
        return header is not None and hmac.compare_digest(header.strip(), self._auth_header)

    def _register(self, conn: socket.socket) -> None:
        with self._lock:
            self._conns.add(conn)
            self._clients_total += 1

    def _unregister(self, conn: socket.socket) -> None:
        with self._lock:
            self._conns.discard(conn)

    def _next_jpeg(self, seq: int) -> bytes | None:
        frames = self._frames
        if isinstance(frames, FrameSource):
            try:
                frame = frames.latest(timeout=0.5)
            except EndOfStream:
                self._stopping.wait(0.5)
                return None
            except CameraError as exc:
                self._note_error(str(exc))
                return None
            return frame.jpeg if frame.jpeg is not None else encode_jpeg(frame.image, self._quality)
        out = frames(seq)
        if isinstance(out, bytes | bytearray | memoryview):
            return bytes(out)
        if isinstance(out, np.ndarray):
            return encode_jpeg(out, self._quality)
        raise CameraError(f"frame callback returned {type(out).__name__}, not an image or bytes")

    def _note_error(self, text: str) -> None:
        with self._lock:
            self._errors += 1
            self._last_error = text

    def _produce(self) -> None:
        period = 1.0 / self._fps if self._fps else 0.0
        next_t = time.monotonic()
        seq = 0
        pending: collections.deque[tuple[float, bytes, float]] = collections.deque()
        published = self._published
        while not self._stopping.is_set():
            try:
                jpeg = self._next_jpeg(seq + 1)
            except Exception as exc:  # a broken callback must not kill the server
                self._note_error(f"{type(exc).__name__}: {exc}")
                log.warning("MjpegServer: frame callback failed: %s", exc)
                jpeg = None
                self._stopping.wait(min(0.5, period or 0.5))
            now = time.monotonic()
            if jpeg is not None:
                seq += 1
                with self._lock:
                    self._produced += 1
                pending.append((now + self._delay, jpeg, time.time()))
                if len(pending) > 10_000:
                    pending.popleft()
            while pending and pending[0][0] <= now:
                _, data, stamp = pending.popleft()
                published.put(published.seq + 1, data, stamp)
            if period:
                next_t += period
                wait = next_t - time.monotonic()
                if wait < -period:  # fell behind (slow callback): do not try to catch up
                    next_t = time.monotonic()
                elif wait > 0:
                    self._stopping.wait(wait)
