"""MJPEG over HTTP (``multipart/x-mixed-replace``) with newest-frame semantics.

:class:`MjpegSource` runs one reader thread per camera. The thread streams the HTTP response with
httpx (``iter_raw()`` without a chunk size, so bytes are handled as soon as they arrive), splits it
into parts with :class:`MultipartParser`, decodes each JPEG and keeps only the newest frame. A
consumer that is slower than the camera therefore never falls behind: frames that nobody asked for
are replaced, never queued (socket buffers do not fill up either, since the thread keeps reading).

The thread reconnects, with exponential backoff, when the connection fails, ends, or stalls (no
bytes for ``timeout`` seconds, or bytes but no complete frame for ``3 * timeout``). Memory is
bounded by ``max_frame_bytes`` plus one network chunk: a part larger than that, and junk between
parts, are skipped without being buffered.

Credentials (basic or digest, chosen from the camera's challenge) come from, in this order, the
``auth`` argument, the URL's userinfo, or the environment variables ``CABLEREF_CAMERA_USER`` and
``CABLEREF_CAMERA_PASSWORD``. They never appear in logs, errors, reprs or stats: URLs are shown
through :func:`~cableref.camera.base.redact_url` and error texts are scrubbed of the password.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import threading
import time
from collections.abc import Generator, Mapping
from typing import Any
from urllib.parse import unquote, urlsplit, urlunsplit

import httpx

from cableref import _core
from cableref.base.errors import CameraError, InputError
from cableref.camera.base import (
    _SECRET_QUERY_KEYS,
    NewestFrameSlot,
    SourceBase,
    check_complete,
    decode_gray_image,
    redact_url,
)
from cableref.camera.base import Frame as Frame

log = logging.getLogger("cableref.camera")

ENV_USER = "CABLEREF_CAMERA_USER"
ENV_PASSWORD = "CABLEREF_CAMERA_PASSWORD"

_HEADER_LIMIT = 16 * 1024
_HEADER_END = re.compile(rb"\r?\n\r?\n")
_SNIFF_BOUNDARY = re.compile(rb"(?:^|\n)--([!-~]{1,100})\r?\n")


class MultipartParser:
    """Incremental, bounded parser of a ``multipart/x-mixed-replace`` body.

    Feed it bytes as they arrive; :meth:`feed` returns the parts completed so far as
    ``(body, headers)`` (header names lower-case). Parts with a ``Content-Length`` are cut at that
    length; parts without one end at the next delimiter. A part whose declared or actual size
    exceeds ``max_part_bytes``, a part whose headers exceed 16 KB, and a part cut short by the next
    delimiter (truncated) are dropped and counted in :attr:`dropped`; bytes outside parts are
    skipped and counted in :attr:`junk_bytes`. The buffer never holds more than
    ``max_part_bytes`` plus one chunk.

    The boundary may be given with or without leading dashes (cameras disagree on whether the
    ``boundary=`` parameter includes them); with ``None`` it is taken from the first line that
    starts with ``--``.
    """

    _SEEK, _HEADERS, _BODY = 0, 1, 2

    def __init__(self, boundary: str | bytes | None, max_part_bytes: int) -> None:
        if max_part_bytes < 1:
            raise CameraError(f"max_frame_bytes: expected a positive size, got {max_part_bytes}")
        self._delim: bytes | None = None
        if boundary is not None:
            self._set_boundary(
                boundary.encode("latin-1") if isinstance(boundary, str) else boundary
            )
        self._max = int(max_part_bytes)
        self._buf = bytearray()
        self._state = self._SEEK
        self._length: int | None = None
        self._headers: dict[str, str] = {}
        self._scan = 0
        self.parts = 0
        self.dropped = 0
        self.junk_bytes = 0

    def _set_boundary(self, token: bytes) -> None:
        token = token.strip().strip(b'"').lstrip(b"-")
        if not token:
            raise CameraError("multipart boundary is empty")
        self._delim = b"--" + token

    @property
    def boundary(self) -> bytes | None:
        """The delimiter searched for (``--token``), once known."""
        return self._delim

    def feed(self, data: bytes) -> list[tuple[bytes, dict[str, str]]]:
        out: list[tuple[bytes, dict[str, str]]] = []
        if data:
            self._buf += data
        while self._step(out):
            pass
        return out

    def _skip(self, n: int) -> None:
        """Discard the first n bytes of the buffer as junk."""
        if n > 0:
            self.junk_bytes += n
            del self._buf[:n]

    def _step(self, out: list[tuple[bytes, dict[str, str]]]) -> bool:
        """One step of the parser in its state; False when it needs more data."""
        if self._state == self._SEEK:
            return self._seek()
        if self._state == self._HEADERS:
            return self._read_headers()
        return self._read_body(out)

    def _seek(self) -> bool:
        """Find the next delimiter (sniffing the boundary first when it is not known)."""
        buf = self._buf
        if self._delim is None:
            m = _SNIFF_BOUNDARY.search(buf)
            if m is None:
                keep = 200
                if len(buf) > keep:
                    self._skip(len(buf) - keep)
                return False
            self._set_boundary(m.group(1))
        assert self._delim is not None
        i = buf.find(self._delim)
        if i < 0:
            keep = len(self._delim) - 1
            if len(buf) > keep:
                self._skip(len(buf) - keep)
            return False
        junk = bytes(buf[:i]).strip()
        self.junk_bytes += len(junk)
        del buf[: i + len(self._delim)]
        self._state = self._HEADERS
        return True

    def _read_headers(self) -> bool:
        """A part's headers, and its length when it gives one."""
        buf = self._buf
        if buf[:2] == b"--":  # closing delimiter "--token--": the stream is over
            del buf[:2]
            self._state = self._SEEK
            return True
        m = _HEADER_END.search(buf, 0, _HEADER_LIMIT + 4)
        if m is None:
            if len(buf) > _HEADER_LIMIT:
                self.dropped += 1
                self._state = self._SEEK
                return True
            return False
        self._headers = _parse_headers(bytes(buf[: m.start()]))
        del buf[: m.end()]
        self._length = _content_length(self._headers)
        if self._length is not None and self._length > self._max:
            self.dropped += 1  # skip it by seeking the next delimiter, never buffer it
            self._state = self._SEEK
            return True
        self._state = self._BODY
        self._scan = 0
        return True

    def _emit(self, out: list[tuple[bytes, dict[str, str]]], n: int, cut: int) -> bool:
        """The body is the first ``n`` bytes; the buffer is cut at ``cut``; seek the next part."""
        body = _copy(self._buf, n)
        del self._buf[:cut]
        self._state = self._SEEK
        self.parts += 1
        out.append((body, self._headers))
        return True

    def _drop(self, cut: int | None = None) -> bool:
        """A part dropped (truncated or too large): cut the buffer there and seek the next."""
        self.dropped += 1
        if cut is not None:
            del self._buf[:cut]
        self._state = self._SEEK
        return True

    def _read_body(self, out: list[tuple[bytes, dict[str, str]]]) -> bool:
        """A part's body: by its length when it gave one, else up to the next delimiter."""
        buf = self._buf
        assert self._delim is not None
        d = self._delim
        length = self._length
        limit = len(buf) if length is None else min(len(buf), length + len(d))
        j = buf.find(d, self._scan, limit)
        if length is not None:
            if 0 <= j < length:  # the next part starts before this one is complete: truncated
                return self._drop(j)
            if len(buf) >= length:
                return self._emit(out, length, length)
            self._scan = max(0, len(buf) - len(d) + 1)
            return False
        if j >= 0:
            end = j
            while end > 0 and buf[end - 1] in b"\r\n":
                end -= 1
            if end > self._max:  # arrived in one chunk, so not caught below: dropped all the same
                return self._drop(j)
            return self._emit(out, end, j)
        if len(buf) > self._max + len(d):
            return self._drop()
        self._scan = max(0, len(buf) - len(d) + 1)
        return False


def _content_length(headers: dict[str, str]) -> int | None:
    """A part's Content-Length, None when it has none or one that is no length."""
    cl = headers.get("content-length")
    if cl is None:
        return None
    try:
        n = int(cl.strip())
    except ValueError:
        return None
    return n if n >= 0 else None


def _copy(buf: bytearray, n: int) -> bytes:
    """``bytes(buf[:n])`` with one copy instead of two."""
    with memoryview(buf) as view:
        return bytes(view[:n])


def _parse_headers(block: bytes) -> dict[str, str]:
    headers: dict[str, str] = {}
    for raw in block.split(b"\n"):
        line = raw.strip()
        name, sep, value = line.partition(b":")
        if sep and name:
            headers[name.decode("latin-1").strip().lower()] = value.decode("latin-1").strip()
    return headers


def _boundary_from_content_type(ctype: str) -> str | None:
    for param in ctype.split(";")[1:]:
        key, sep, value = param.strip().partition("=")
        if sep and key.strip().lower() == "boundary":
            value = value.strip().strip('"').strip()
            return value or None
    return None


class _AutoAuth(httpx.Auth):
    """Basic or digest, whichever the camera's ``WWW-Authenticate`` challenge asks for.

    The first request goes without credentials; once the scheme is known, later requests (the
    reconnects) send the right one at once.
    """

    def __init__(self, user: str, password: str) -> None:
        self._basic = httpx.BasicAuth(user, password)
        self._digest = httpx.DigestAuth(user, password)
        self._scheme: str | None = None

    def auth_flow(self, request: httpx.Request) -> Generator[httpx.Request, httpx.Response, None]:
        if self._scheme == "basic":
            yield from self._basic.auth_flow(request)
            return
        if self._scheme == "digest":
            yield from self._digest.auth_flow(request)
            return
        response = yield request
        if response.status_code != 401:
            return
        challenge = response.headers.get("www-authenticate", "").strip().lower()
        if challenge.startswith("digest"):
            self._scheme = "digest"
            yield from self._digest.auth_flow(request)
        else:
            self._scheme = "basic"
            yield from self._basic.auth_flow(request)


def split_credentials(url: str) -> tuple[str, tuple[str, str] | None]:
    """Return the URL without userinfo and the ``(user, password)`` it carried, if any."""
    parts = urlsplit(url)
    if "@" not in parts.netloc:
        return url, None
    userinfo, host = parts.netloc.rsplit("@", 1)
    user, _, password = userinfo.partition(":")
    clean = urlunsplit((parts.scheme, host, parts.path, parts.query, parts.fragment))
    return clean, (unquote(user), unquote(password))


def _query_secrets(url: str) -> list[str]:
    """Values of credential-like query parameters (``?user=...&pwd=...``), to scrub them."""
    out = []
    for item in urlsplit(url).query.split("&"):
        key, sep, value = item.partition("=")
        if sep and value and key.lower() in _SECRET_QUERY_KEYS:
            out += [value, unquote(value)]
    return out


_LOG_SECRETS: set[str] = set()
_LOG_SECRETS_LOCK = threading.Lock()


class _ScrubFilter(logging.Filter):
    """Removes camera secrets from httpx/httpcore log records (httpx logs request URLs)."""

    def filter(self, record: logging.LogRecord) -> bool:
        with _LOG_SECRETS_LOCK:
            secrets = sorted(_LOG_SECRETS, key=len, reverse=True)
        if not secrets:
            return True
        text = record.getMessage()
        if any(s in text for s in secrets):
            for s in secrets:
                text = text.replace(s, "***")
            record.msg, record.args = text, None
        return True


def _register_secrets(secrets: list[str]) -> None:
    with _LOG_SECRETS_LOCK:
        first = not _LOG_SECRETS
        _LOG_SECRETS.update(s for s in secrets if len(s) >= 3)
    if first:
        for name in ("httpx", "httpcore"):
            logging.getLogger(name).addFilter(_ScrubFilter())


class _Fatal(CameraError):
    """An error that reconnecting cannot fix (authentication refused)."""


class MjpegSource(SourceBase):
    """An MJPEG-over-HTTP camera; see the module docs.

    Args:
        url: ``http://`` or ``https://`` URL of the stream (a URL that returns single
            ``image/jpeg`` responses is polled instead).
        timeout: seconds without bytes after which the stream counts as stalled and is reopened;
            also the connect timeout.
        max_frame_bytes: the largest part kept; larger ones are skipped unbuffered.
        auth: ``(user, password)`` (basic or digest, from the camera's challenge) or any
            ``httpx.Auth``; overrides credentials in the URL and in the environment.
        headers: extra request headers (never logged).
        reconnect_delay: first backoff delay in seconds, doubled after each failed attempt ...
        max_reconnect_delay: ... up to this; reset after a frame arrives.
        verify: TLS certificate verification for ``https`` (cameras often have self-signed ones).
        region_decode: follow :meth:`set_region_hint` (decode only the tracked board's
            neighbourhood, where the build can); False decodes every frame whole.
    """

    def __init__(
        self,
        url: str,
        *,
        timeout: float = 5.0,
        max_frame_bytes: int = 8_000_000,
        auth: tuple[str, str] | httpx.Auth | None = None,
        headers: Mapping[str, str] | None = None,
        reconnect_delay: float = 0.1,
        max_reconnect_delay: float = 5.0,
        verify: bool = True,
        region_decode: bool = True,
    ) -> None:
        url = str(url)
        self._display_url = redact_url(url)
        if not url.lower().startswith(("http://", "https://")):
            raise CameraError(f"url: expected http:// or https://, got {self._display_url!r}")
        if not (timeout > 0.0 and timeout < float("inf")):
            raise CameraError(f"timeout: expected a positive number of seconds, got {timeout!r}")
        if max_frame_bytes < 1000:
            raise CameraError(f"max_frame_bytes: expected at least 1000, got {max_frame_bytes}")
        self._url, url_creds = split_credentials(url)
        self._secrets: list[str] = []
        creds: tuple[str, str] | None = None
        self._auth: httpx.Auth | None
        if isinstance(auth, httpx.Auth):
            self._auth = auth
        else:
            if auth is not None:
                if not (isinstance(auth, tuple) and len(auth) == 2):
                    raise CameraError("auth: expected (user, password) or an httpx.Auth")
                creds = (str(auth[0]), str(auth[1]))
            elif url_creds is not None:
                creds = url_creds
            elif os.environ.get(ENV_USER) or os.environ.get(ENV_PASSWORD):
                creds = (os.environ.get(ENV_USER, ""), os.environ.get(ENV_PASSWORD, ""))
            self._auth = _AutoAuth(*creds) if creds is not None else None
        if creds is not None and creds[1]:
            self._secrets.append(creds[1])
        self._secrets += _query_secrets(url)
        if self._secrets:
            self._secrets.append(url)
            _register_secrets(self._secrets)
        self._has_credentials = self._auth is not None
        self._timeout = float(timeout)
        self._max_frame_bytes = int(max_frame_bytes)
        self._headers = dict(headers or {})
        self._reconnect_delay = float(reconnect_delay)
        self._max_reconnect_delay = float(max_reconnect_delay)
        self._verify = verify

        self._slot = NewestFrameSlot(f"camera {self._display_url}")
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._bytes = 0
        self._dropped = 0
        self._junk = 0
        self._connections = 0
        self._failures = 0
        self._connected = False
        self._last_error = ""
        self._started = time.monotonic()
        self._first_frame_s: float | None = None
        self._region_hint: tuple[int, int, int, int] | None = None
        self._region_decode = bool(region_decode) and _core.JPEG_REGION_DECODE
        self._region_frames = 0
        self._thread = threading.Thread(
            target=self._run, name=f"MjpegSource {self._display_url}", daemon=True
        )
        self._thread.start()

    # -- public ------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The stream URL with credentials redacted."""
        return self._display_url

    def latest(self, timeout: float = 5.0) -> Frame:
        """The newest frame, newer than the last one returned; see :class:`FrameSource`."""
        return self._slot.wait_newer(timeout, self._why)

    def peek(self) -> Frame | None:
        """The newest frame without taking it (see :meth:`NewestFrameSlot.peek`); None before
        the first."""
        return self._slot.peek()

    def set_region_hint(self, rect: tuple[int, int, int, int] | None) -> None:
        """Decode only the rectangle ``(x0, y0, x1, y1)`` of the frames that come from now on
        (where this build can: ``_core.JPEG_REGION_DECODE``), or whole frames again with None.

        The pose sensor's tracker sets it to the board's neighbourhood (about 0.6 ms less than a
        whole 1280 x 720 decode, ``benches/bench_pose.py``); :attr:`Frame.gray` still decodes a
        whole frame when asked.
        """
        if rect is not None:
            x0, y0, x1, y1 = (int(v) for v in rect)
            rect = (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None
        self._region_hint = rect  # one reference: the reader thread reads it per part

    def stats(self) -> dict[str, Any]:
        """``fps`` (last 2 s), ``frames``, ``superseded``, ``reconnects``, ``connect_failures``,
        ``dropped_parts``, ``junk_bytes``, ``bytes``, ``connected``, ``width``, ``height``,
        ``first_frame_s`` (connect to first frame), ``last_error`` (redacted), ``url`` (redacted).
        """
        s = self._slot.counters()
        with self._lock:
            s.update(
                {
                    "url": self._display_url,
                    "reconnects": max(0, self._connections - 1),
                    "connect_failures": self._failures,
                    "dropped_parts": self._dropped,
                    "region_frames": self._region_frames,
                    "junk_bytes": self._junk,
                    "bytes": self._bytes,
                    "connected": self._connected,
                    "first_frame_s": self._first_frame_s,
                    "last_error": self._last_error or None,
                }
            )
        return s

    def close(self) -> None:
        """Stop the reader thread (interrupting a blocked read) and wait for it (bounded)."""
        self._stop.set()
        self._shutdown_socket()
        self._slot.close()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=self._timeout + 2.0)

    def __repr__(self) -> str:
        return (
            f"MjpegSource({self._display_url!r}, timeout={self._timeout:g}, "
            f"max_frame_bytes={self._max_frame_bytes}, "
            f"auth={'***' if self._has_credentials else None})"
        )

    # -- internals ---------------------------------------------------------------------------

    def _scrub(self, text: str) -> str:
        for secret in self._secrets:
            text = text.replace(secret, "***")
        return text

    def _why(self) -> str:
        with self._lock:
            if self._last_error:
                return f"last error: {self._last_error}"
            return "connected, but no frame" if self._connected else "not connected yet"

    def _set_error(self, text: str, *, fatal: bool = False) -> None:
        text = self._scrub(text)
        with self._lock:
            repeated = text == self._last_error
            self._last_error = text
        # the first occurrence of an error is a warning; the same error on every retry is not;
        # a fatal one is raised to the reader as the error itself: once is enough
        log.log(
            logging.DEBUG if repeated or fatal else logging.WARNING,
            "camera %s: %s",
            self._display_url,
            text,
        )

    def _shutdown_socket(self) -> None:
        with self._lock:
            sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def _run(self) -> None:
        delay = self._reconnect_delay
        timeout = httpx.Timeout(self._timeout)
        with httpx.Client(timeout=timeout, verify=self._verify, follow_redirects=True) as client:
            while not self._stop.is_set():
                got_frame = False
                try:
                    got_frame = self._stream_once(client)
                except _Fatal as exc:
                    self._set_error(str(exc), fatal=True)
                    self._slot.fail(CameraError(self._scrub(str(exc))))
                    return
                except CameraError as exc:
                    if not self._stop.is_set():
                        self._set_error(str(exc))
                except httpx.TimeoutException as exc:
                    if not self._stop.is_set():
                        self._set_error(f"stalled: no data for {self._timeout:g} s ({_name(exc)})")
                except (httpx.HTTPError, OSError) as exc:
                    if not self._stop.is_set():
                        self._set_error(f"{_name(exc)}: {exc}")
                except Exception as exc:  # never let the reader thread die silently
                    if not self._stop.is_set():
                        self._set_error(f"unexpected {_name(exc)}: {exc}")
                finally:
                    with self._lock:
                        self._sock = None
                        self._connected = False
                if self._stop.is_set():
                    break
                if got_frame:
                    delay = self._reconnect_delay
                self._stop.wait(delay)
                if not got_frame:
                    delay = min(delay * 2.0, self._max_reconnect_delay)

    def _stream_once(self, client: httpx.Client) -> bool:
        """One connection: stream parts until failure; True when at least one frame arrived."""
        t0 = time.monotonic()
        try:
            with client.stream("GET", self._url, headers=self._headers, auth=self._auth) as resp:
                return self._consume(resp, t0)
        except (httpx.ConnectError, httpx.ConnectTimeout):
            with self._lock:
                self._failures += 1
            raise

    def _consume(self, resp: httpx.Response, t0: float) -> bool:
        code = resp.status_code
        if code in (401, 403):
            what = "refused the credentials" if self._has_credentials else "requires credentials"
            hint = (
                ""
                if self._has_credentials
                else f" (give them in the URL, with auth=, or in {ENV_USER}/{ENV_PASSWORD})"
            )
            raise _Fatal(
                f"camera {self._display_url} {what}: HTTP {code} authentication failed{hint}"
            )
        if code != 200:
            with self._lock:
                self._failures += 1
            raise CameraError(f"HTTP {code} {resp.reason_phrase}")
        stream = resp.extensions.get("network_stream")
        sock = stream.get_extra_info("socket") if stream is not None else None
        with self._lock:
            self._sock = sock if isinstance(sock, socket.socket) else None
            self._connections += 1
            self._connected = True
        if self._stop.is_set():
            return False
        ctype = resp.headers.get("content-type", "")
        if ctype.lower().startswith("image/"):
            return self._consume_single(resp, t0)
        parser = MultipartParser(_boundary_from_content_type(ctype), self._max_frame_bytes)
        got = False
        last_frame = time.monotonic()
        dropped = junk = 0
        for chunk in resp.iter_raw():
            if self._stop.is_set():
                return got
            parts = parser.feed(chunk)
            for body, headers in parts:
                if self._publish(body, headers, t0):
                    got = True
                    last_frame = time.monotonic()
            with self._lock:
                self._bytes += len(chunk)
                self._dropped += parser.dropped - dropped
                self._junk += parser.junk_bytes - junk
            dropped, junk = parser.dropped, parser.junk_bytes
            if time.monotonic() - last_frame > 3.0 * self._timeout:
                raise CameraError(
                    f"no complete frame for {3.0 * self._timeout:g} s although data arrives"
                )
        if not got and parser.boundary is None and not ctype.lower().startswith("multipart/"):
            # Not a camera at all (a web page, a JSON API): reconnecting cannot fix that.
            got_type = ctype.split(";")[0].strip() or "no Content-Type"
            raise _Fatal(
                f"camera {self._display_url}: got {got_type}, not an MJPEG stream "
                "(multipart/x-mixed-replace)"
            )
        raise CameraError("the camera closed the stream")

    def _consume_single(self, resp: httpx.Response, t0: float) -> bool:
        body = bytearray()
        for chunk in resp.iter_raw():
            with self._lock:
                self._bytes += len(chunk)
            body += chunk
            if len(body) > self._max_frame_bytes:
                with self._lock:
                    self._dropped += 1
                raise CameraError(f"snapshot larger than max_frame_bytes={self._max_frame_bytes}")
        headers = {k.lower(): v for k, v in resp.headers.items()}
        return self._publish(bytes(body), headers, t0)

    def _publish(self, body: bytes, headers: Mapping[str, str], t0: float) -> bool:
        hint = self._region_hint if self._region_decode else None
        region: tuple[tuple[int, int, int, int], tuple[int, int]] | None = None
        try:
            if hint is not None and body[:2] == b"\xff\xd8":
                check_complete(body, "MJPEG part")
                try:
                    image, rect, size = _core.decode_gray_region(body, hint)
                    region = (rect, size)
                except InputError as e:
                    raise CameraError(f"MJPEG part: {e}") from None
            else:
                # the luma only: what the pose sensor reads (the BGR image waits until asked for)
                image = decode_gray_image(body, "MJPEG part")
        except CameraError:
            with self._lock:
                self._dropped += 1
            return False
        if region is not None:
            with self._lock:
                self._region_frames += 1
        captured: float | None = None
        stamp = headers.get("x-timestamp")
        if stamp:
            try:
                captured = float(stamp)
            except ValueError:
                captured = None
        self._slot.publish(image, body, captured, gray_only=True, region=region)
        if self._first_frame_s is None:
            with self._lock:
                self._first_frame_s = time.monotonic() - t0
        return True


def _name(exc: BaseException) -> str:
    return type(exc).__name__
