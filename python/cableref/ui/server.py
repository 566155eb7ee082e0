"""The live view's web page: a Starlette app served by uvicorn in a thread of its own.

Endpoints (all of them behind the token when there is one):

- ``/``: the page; ``/static/live.js``, ``/static/live.css`` and ``/static/favicon.svg`` (also
  ``/favicon.ico``): its script, style and icon, served by the package (no CDN: cells are often
  offline). These files are the package's, the same for everyone and without any of the run's
  data, so they need no token (a page opened with ``?token=`` loads them by plain URLs);
- ``/events``: the state as server-sent events, one JSON object per change (a slow client gets
  the newest state, never a queue of old ones);
- ``/api/state``: the state once, as JSON;
- ``/stream.mjpg``: the annotated camera image, ``multipart/x-mixed-replace``; ``/snapshot.jpg``
  (with ``X-Frame-Seq``, the camera frame it shows, and ``X-Detection-Drawn``: 1 when the
  measurement of that frame found the pattern and its corners are drawn, 0 when not);
- ``/api/halt`` (POST only): the HALT button; it needs the header ``X-Cableref-Halt: 1`` too (a
  custom header that no cross-site form can send).

Security: the server binds ``127.0.0.1`` unless told otherwise. On any other address a random
token is made, printed in the page's URL, and every request must carry it (``?token=``, the header
``X-Cableref-Token`` or ``Authorization: Bearer``); without it the answer is 401 and nothing
changes. Every request's ``Host`` must name this server (:class:`HostGuard`): an IP address, or a
name it may be reached by (``localhost``, this machine's name, the bound name); any other is 421,
so a web page that rebinds its own domain name to 127.0.0.1 (DNS rebinding) reads nothing and
cannot press HALT. The streams are bounded (:data:`MAX_EVENT_CLIENTS` server-sent-event clients,
:data:`MAX_STREAM_CLIENTS` camera streams): one more is refused with 503 and says why. The page
has no command that moves the robot.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import secrets
import socket
import threading
import time
from collections.abc import AsyncIterator
from importlib import resources
from types import TracebackType
from typing import Any, Self
from urllib.parse import parse_qs

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, PlainTextResponse, Response, StreamingResponse
from starlette.routing import Route
from starlette.types import ASGIApp, Receive, Scope, Send

from cableref.base.errors import CablerefError
from cableref.ui.live import LiveView, lower_thread_priority

DEFAULT_HOST = "127.0.0.1"
_WAIT_S = 1.0  # the longest a stream sleeps without a change (it looks whether the view closed)
_HEARTBEAT_S = 5.0
_BOUNDARY = "cablerefframe"
#: The most server-sent-event clients (pages) and camera streams served at once: viewers must not
#: take the measurement's CPU or the process's file descriptors.
MAX_EVENT_CLIENTS = 16
MAX_STREAM_CLIENTS = 4


class LiveViewError(CablerefError):
    """The live view could not start (the address or port cannot be bound)."""


def _static(name: str) -> bytes:
    return resources.files("cableref.ui").joinpath("static", name).read_bytes()


#: The package's own files, served without the token (they hold nothing of the run).
PUBLIC_PATHS = frozenset(
    {"/static/live.js", "/static/live.css", "/static/favicon.svg", "/favicon.ico"}
)


class TokenGuard:
    """ASGI middleware: 401 for every request without the token (when there is one), but for
    the page's script, style and icon (:data:`PUBLIC_PATHS`)."""

    def __init__(self, app: ASGIApp, token: str | None) -> None:
        self.app = app
        self.token = token

    def _carries(self, scope: Scope) -> bool:
        assert self.token is not None
        given: list[str] = []
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        given += query.get("token", [])
        for key, value in scope.get("headers", []):
            k = key.decode("latin-1").lower()
            v = value.decode("latin-1")
            if k == "x-cableref-token":
                given.append(v)
            elif k == "authorization" and v.lower().startswith("bearer "):
                given.append(v[7:].strip())
        want = self.token.encode()
        return any(hmac.compare_digest(g.encode(), want) for g in given)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (
            scope["type"] == "http"
            and self.token is not None
            and scope.get("path") not in PUBLIC_PATHS
            and not self._carries(scope)
        ):
            resp = PlainTextResponse(
                "401 Unauthorized: this live view needs its token (the ?token=... of the URL "
                "it printed when it started)\n",
                status_code=401,
                headers={"WWW-Authenticate": 'Bearer realm="cableref live view"'},
            )
            await resp(scope, receive, send)
            return
        await self.app(scope, receive, send)


def _host_name(value: str) -> str:
    """The host of a ``Host`` header, without its port and brackets, lower case."""
    v = value.strip().lower()
    if v.startswith("["):  # [::1]:8080
        return v[1 : v.find("]")] if "]" in v else v
    return v.rsplit(":", 1)[0] if v.count(":") == 1 else v


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def allowed_host_names(bound: str) -> frozenset[str]:
    """The names (besides IP addresses) a server bound to ``bound`` may be reached by."""
    names = {"localhost", "localhost.localdomain"}
    for name in (socket.gethostname(), socket.getfqdn()):
        if name:
            names.add(name.lower())
    if bound and not _is_ip(bound):
        names.add(bound.lower())
    return frozenset(names)


class HostGuard:
    """ASGI middleware: 421 for a request whose ``Host`` names another server (DNS rebinding:
    a page of another domain that resolves to this address), 400 for one without a Host.

    An IP address in ``Host`` is accepted (a rebinding needs a domain name); a name must be one
    of ``names``."""

    def __init__(self, app: ASGIApp, names: frozenset[str]) -> None:
        self.app = app
        self.names = names

    def allows(self, host_header: str | None) -> bool:
        if host_header is None:
            return False
        host = _host_name(host_header)
        return _is_ip(host) or host in self.names

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            host = next(
                (v.decode("latin-1") for k, v in scope.get("headers", []) if k == b"host"), None
            )
            if not self.allows(host):
                code = 400 if host is None else 421
                resp = PlainTextResponse(
                    f"{code}: this live view answers only requests to its own address "
                    f"(Host {host!r} names another server)\n"
                    if host is not None
                    else "400: a request without a Host header\n",
                    status_code=code,
                )
                await resp(scope, receive, send)
                return
        await self.app(scope, receive, send)


class _Slots:
    """A bounded count of open streams of one kind (the app's event loop is one thread)."""

    def __init__(self, limit: int, what: str) -> None:
        self.limit = limit
        self.what = what
        self.used = 0

    def refusal(self) -> Response | None:
        if self.used < self.limit:
            return None
        return PlainTextResponse(
            f"503: {self.used} {self.what} are open already, the most this live view serves; "
            "close one and reload\n",
            status_code=503,
            headers={"Retry-After": "5"},
        )


class _Held:
    """The body of one open stream, holding its slot until the stream ends however it ends:
    exhausted, closed (the client went away, the server closes) or never started and dropped."""

    def __init__(self, slots: _Slots, body: AsyncIterator[Any]) -> None:
        self._slots = slots
        self._body = body
        self._held = True
        slots.used += 1

    def _release(self) -> None:
        if self._held:
            self._held = False
            self._slots.used -= 1

    def __aiter__(self) -> _Held:
        return self

    async def __anext__(self) -> Any:
        try:
            return await self._body.__anext__()
        except BaseException:
            self._release()
            raise

    async def aclose(self) -> None:
        self._release()
        aclose = getattr(self._body, "aclose", None)
        if aclose is not None:
            await aclose()

    def __del__(self) -> None:
        self._release()


_NO_CACHE = {"Cache-Control": "no-store"}


def _sse(st: dict[str, Any], version: int) -> str:
    return f"data: {json.dumps({**st, 'version': version})}\n\n"


def _part(seq: int, jpeg: bytes) -> bytes:
    head = (
        f"--{_BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
        f"Content-Length: {len(jpeg)}\r\nX-Frame-Seq: {seq}\r\n\r\n"
    )
    return head.encode() + jpeg + b"\r\n"


class _Endpoints:
    """The live view's endpoints (see the module's docstring), one method each."""

    def __init__(self, view: LiveView) -> None:
        self.view = view
        self.page = _static("index.html")
        self.script = _static("live.js")
        self.style = _static("live.css")
        self.icon = _static("favicon.svg")
        self.event_slots = _Slots(MAX_EVENT_CLIENTS, "live pages (event streams)")
        self.stream_slots = _Slots(MAX_STREAM_CLIENTS, "camera streams")
        # the next change of the state and of the image: set (and replaced) at each change
        self._changed: dict[str, asyncio.Event] | None = None

    def _change(self, what: str) -> asyncio.Event:
        """The event of the next change of ``what`` ("state", "image"), on the server's loop;
        the view wakes it from its threads (:meth:`LiveView.on_change`)."""
        if self._changed is None:
            loop = asyncio.get_running_loop()
            self._changed = {"state": asyncio.Event(), "image": asyncio.Event()}

            def wake(kind: str) -> None:  # from the view's threads
                loop.call_soon_threadsafe(self._wake, kind)

            self.view.on_change(wake)
        return self._changed[what]

    def _wake(self, what: str) -> None:
        if self._changed is not None:
            changed, self._changed[what] = self._changed[what], asyncio.Event()
            changed.set()

    async def _wait(self, changed: asyncio.Event, timeout: float) -> None:
        """Until ``changed`` is set (taken from :meth:`_change` *before* the stream looked at
        the view, so that no change falls between), at most ``timeout`` seconds: a stream
        sleeps while nothing changes rather than polling (the measurement's CPU is not ours)."""
        if self.view.closed:
            return
        try:
            await asyncio.wait_for(changed.wait(), timeout)
        except TimeoutError:
            pass

    async def index(self, request: Request) -> Response:
        return Response(self.page, media_type="text/html; charset=utf-8", headers=_NO_CACHE)

    async def js(self, request: Request) -> Response:
        return Response(self.script, media_type="text/javascript; charset=utf-8", headers=_NO_CACHE)

    async def css(self, request: Request) -> Response:
        return Response(self.style, media_type="text/css; charset=utf-8", headers=_NO_CACHE)

    async def favicon(self, request: Request) -> Response:
        return Response(
            self.icon, media_type="image/svg+xml", headers={"Cache-Control": "max-age=86400"}
        )

    async def state(self, request: Request) -> Response:
        version, st = self.view.snapshot()
        return JSONResponse({**st, "version": version}, headers=_NO_CACHE)

    async def _states(self, request: Request) -> AsyncIterator[str]:
        """Every new state (a slow client gets the newest, not a queue), a heartbeat meanwhile,
        and the last state once the view closes (the run's end)."""
        view = self.view
        sent = -1
        last = time.monotonic()
        while not view.closed:
            changed = self._change("state")
            version = view.version()
            if version != sent:
                version, st = view.snapshot()
                sent = version
                last = time.monotonic()
                yield _sse(st, version)
            elif time.monotonic() - last > _HEARTBEAT_S:
                last = time.monotonic()
                yield ": alive\n\n"
            if await request.is_disconnected():
                return
            await self._wait(changed, min(_WAIT_S, _HEARTBEAT_S))
        version, st = view.snapshot()
        if version != sent:
            yield _sse(st, version)

    async def events(self, request: Request) -> Response:
        refused = self.event_slots.refusal()
        if refused is not None:
            return refused
        return StreamingResponse(
            _Held(self.event_slots, self._states(request)),
            media_type="text/event-stream",
            headers={**_NO_CACHE, "X-Accel-Buffering": "no"},
        )

    async def _frames(self) -> AsyncIterator[bytes]:
        view = self.view
        view.viewer(+1)
        try:
            sent = 0
            while not view.closed:
                changed = self._change("image")
                seq, jpeg = view.jpeg()
                if seq != sent and jpeg:
                    sent = seq
                    yield _part(seq, jpeg)
                await self._wait(changed, _WAIT_S)
        finally:
            view.viewer(-1)

    async def stream(self, request: Request) -> Response:
        refused = self.stream_slots.refusal()
        if refused is not None:
            return refused
        return StreamingResponse(
            _Held(self.stream_slots, self._frames()),
            media_type=f"multipart/x-mixed-replace; boundary={_BOUNDARY}",
            headers=_NO_CACHE,
        )

    async def snapshot(self, request: Request) -> Response:
        view = self.view
        view.viewer(+1)
        try:
            for _ in range(40):  # a first frame may still be on its way
                jpeg, drawn = view.image()
                if jpeg and drawn is not None:
                    headers = {
                        **_NO_CACHE,
                        "X-Frame-Seq": str(drawn[0]),
                        "X-Detection-Drawn": "1" if drawn[1] else "0",
                    }
                    return Response(jpeg, media_type="image/jpeg", headers=headers)
                await asyncio.sleep(0.05)
        finally:
            view.viewer(-1)
        return PlainTextResponse("no frame yet\n", status_code=503)

    async def halt(self, request: Request) -> Response:
        if request.headers.get("x-cableref-halt") != "1":
            return PlainTextResponse(
                "HALT needs the header X-Cableref-Halt: 1 (the page's button sends it)\n",
                status_code=400,
            )
        result = await asyncio.to_thread(self.view.halt, "HALT from the live view")
        return JSONResponse(result, headers=_NO_CACHE)


def create_app(view: LiveView, token: str | None = None, *, host: str = DEFAULT_HOST) -> ASGIApp:
    """The ASGI app of ``view`` bound to ``host``; with ``token``, every request must carry it.
    Requests naming another server in ``Host`` are refused (:class:`HostGuard`)."""
    e = _Endpoints(view)
    app = Starlette(
        routes=[
            Route("/", e.index),
            Route("/static/live.js", e.js),
            Route("/static/live.css", e.css),
            Route("/static/favicon.svg", e.favicon),
            Route("/favicon.ico", e.favicon),
            Route("/api/state", e.state),
            Route("/events", e.events),
            Route("/stream.mjpg", e.stream),
            Route("/snapshot.jpg", e.snapshot),
            Route("/api/halt", e.halt, methods=["POST"]),
        ]
    )
    return HostGuard(TokenGuard(app, token), allowed_host_names(host))


class LiveServer:
    """Serve ``view`` with uvicorn in a daemon thread; ``url`` is what to open (with the token).

    ``host`` ``127.0.0.1`` (the default) needs no token; any other address gets a random one
    (or ``token``). ``port`` 0 picks a free port. ``close()`` lets the open pages receive the
    last state (at most ``linger_s``), then stops the server.
    """

    def __init__(
        self,
        view: LiveView,
        host: str = DEFAULT_HOST,
        port: int = 0,
        *,
        token: str | None = None,
        linger_s: float = 1.5,
    ) -> None:
        self.view = view
        self.host = host
        self.token = token if token is not None else (None if host == DEFAULT_HOST else _token())
        self.linger_s = linger_s
        self._requested_port = int(port)
        self.port = 0
        self._server: Any = None
        self._thread: threading.Thread | None = None

    def start(self, timeout_s: float = 15.0) -> str:
        import uvicorn

        config = uvicorn.Config(
            create_app(self.view, self.token, host=self.host),
            host=self.host,
            port=self._requested_port,
            log_level="warning",
            access_log=False,
            lifespan="off",
            timeout_graceful_shutdown=2,
        )
        server = uvicorn.Server(config)
        self._server = server
        self.view.start()

        def serve() -> None:
            lower_thread_priority()  # the pages take the CPU the measurement leaves
            server.run()

        self._thread = threading.Thread(target=serve, name="cableref-ui-http", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.view.close()
                raise LiveViewError(
                    f"--ui-host/--ui-port: the live view cannot listen on "
                    f"{self.host}:{self._requested_port} (address in use or not on this machine)"
                )
            time.sleep(0.02)
        self.port = int(server.servers[0].sockets[0].getsockname()[1])
        return self.url

    @property
    def url(self) -> str:
        host = self.host
        if host in ("0.0.0.0", "::", ""):
            host = socket.gethostname()
        elif ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def close(self) -> None:
        time.sleep(min(self.linger_s, 0.5))  # the last state reaches the open pages
        self.view.close()
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=self.linger_s + 3.0)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _token() -> str:
    return secrets.token_urlsafe(18)


__all__ = [
    "DEFAULT_HOST",
    "MAX_EVENT_CLIENTS",
    "MAX_STREAM_CLIENTS",
    "HostGuard",
    "LiveServer",
    "LiveViewError",
    "TokenGuard",
    "allowed_host_names",
    "create_app",
]
