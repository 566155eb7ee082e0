"""Test helpers for the camera tests: images that carry their sequence number, and a raw-socket
HTTP server whose behaviour per connection is a script (for hostile and broken streams).

Everything binds 127.0.0.1 only; every thread is a daemon and is joined with a timeout.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

import cv2
import numpy as np

BITS = 16
BLOCK = 16


def seq_image(seq: int, width: int = 320, height: int = 240) -> np.ndarray:
    """A BGR image whose top row of 16 x 16 blocks encodes ``seq`` (16 bits, MSB first)."""
    img = np.full((height, width, 3), 128, np.uint8)
    cv2.putText(img, str(seq), (10, height - 20), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (0, 0, 0), 2)
    for bit in range(BITS):
        on = (seq >> (BITS - 1 - bit)) & 1
        x = bit * BLOCK
        img[0:BLOCK, x : x + BLOCK] = 255 if on else 0
    return img


def read_seq(img: np.ndarray) -> int:
    """Decode the number written by :func:`seq_image` (robust to JPEG compression)."""
    gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    value = 0
    for bit in range(BITS):
        x = bit * BLOCK
        block = gray[4 : BLOCK - 4, x + 4 : x + BLOCK - 4]
        value = (value << 1) | int(block.mean() > 128)
    return value


def jpeg_of(seq: int, width: int = 320, height: int = 240) -> bytes:
    ok, buf = cv2.imencode(".jpg", seq_image(seq, width, height), [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return buf.tobytes()


BOUNDARY = b"frame"
STREAM_HEAD = (
    b"HTTP/1.0 200 OK\r\n"
    b"Content-Type: multipart/x-mixed-replace; boundary=frame\r\n"
    b"Cache-Control: no-cache\r\n\r\n"
)


def part(body: bytes, content_length: bool = True, length: int | None = None) -> bytes:
    head = b"--" + BOUNDARY + b"\r\nContent-Type: image/jpeg\r\n"
    if content_length:
        head += (
            b"Content-Length: " + str(len(body) if length is None else length).encode() + b"\r\n"
        )
    return head + b"\r\n" + body + b"\r\n"


Script = Callable[[socket.socket, int, threading.Event], None]


class ScriptedServer:
    """Accept TCP connections on 127.0.0.1 and run ``script(conn, index, stop)`` for each.

    ``refuse()`` closes the listening socket (connections are refused) and ``listen()`` opens it
    again on the same port.
    """

    def __init__(self, script: Script) -> None:
        self.script = script
        self.stop_event = threading.Event()
        self.connections = 0
        self.requests: dict[int, bytes] = {}  # connection index -> request head
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._conns: list[socket.socket] = []
        self._sock: socket.socket | None = None
        self.port = 0
        self._accept_thread: threading.Thread | None = None
        self.listen()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/stream"

    def listen(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", self.port))
        s.listen(8)
        s.settimeout(0.1)
        self.port = s.getsockname()[1]
        self._sock = s
        self._accept_thread = threading.Thread(target=self._accept, args=(s,), daemon=True)
        self._accept_thread.start()

    def refuse(self) -> None:
        s, self._sock = self._sock, None
        if s is not None:
            s.close()
        if self._accept_thread is not None:
            self._accept_thread.join(timeout=2.0)
        self.drop_all()

    def drop_all(self) -> None:
        with self._lock:
            conns = list(self._conns)
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def _accept(self, s: socket.socket) -> None:
        while not self.stop_event.is_set() and self._sock is s:
            try:
                conn, _ = s.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                index = self.connections
                self.connections += 1
                self._conns.append(conn)
            t = threading.Thread(target=self._serve, args=(conn, index), daemon=True)
            self._threads.append(t)
            t.start()

    def _serve(self, conn: socket.socket, index: int) -> None:
        try:
            conn.settimeout(5.0)
            self.requests[index] = _read_request(conn)
            self.script(conn, index, self.stop_event)
        except OSError:
            pass
        finally:
            try:
                conn.close()
            except OSError:
                pass

    def close(self) -> None:
        self.stop_event.set()
        self.refuse()
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self) -> ScriptedServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_request(conn: socket.socket) -> bytes:
    data = b""
    deadline = time.monotonic() + 5.0
    while b"\r\n\r\n" not in data and time.monotonic() < deadline and len(data) < 65536:
        chunk = conn.recv(4096)
        if not chunk:
            break
        data += chunk
    return data


def send_frames(
    conn: socket.socket,
    stop: threading.Event,
    first: int,
    count: int,
    fps: float = 30.0,
    content_length: bool = True,
) -> int:
    """Send ``count`` good parts numbered from ``first``; returns the next number."""
    seq = first
    for _ in range(count):
        if stop.is_set():
            break
        conn.sendall(part(jpeg_of(seq), content_length))
        seq += 1
        time.sleep(1.0 / fps)
    return seq


def wait_until(pred: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()
