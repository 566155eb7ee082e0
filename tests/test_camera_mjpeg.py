"""MjpegSource against real HTTP servers on 127.0.0.1: lag, recovery, hostile streams, auth."""

from __future__ import annotations

import hashlib
import logging
import re
import socket
import threading
import time
import tracemalloc
from collections.abc import Iterator

import numpy as np
import pytest

from _camera_fakes import (
    STREAM_HEAD,
    ScriptedServer,
    jpeg_of,
    part,
    read_seq,
    send_frames,
    seq_image,
    wait_until,
)
from cableref.base.errors import CameraError
from cableref.camera import MjpegServer, MjpegSource


@pytest.fixture
def camera30() -> Iterator[MjpegServer]:
    """A 30 fps camera whose images carry the server's frame number."""
    with MjpegServer(seq_image, fps=30.0) as srv:
        yield srv


@pytest.mark.slow
def test_slow_consumer_stays_within_3_frames(camera30: MjpegServer) -> None:
    with MjpegSource(camera30.url, timeout=2.0) as cam:
        cam.latest(timeout=3.0)
        behind = []
        last_seq = 0
        for _ in range(12):  # a consumer that needs 200 ms per frame
            time.sleep(0.2)
            frame = cam.latest(timeout=1.0)
            produced = camera30.stats()["frames"]
            behind.append(produced - read_seq(frame.image))
            assert frame.seq > last_seq
            last_seq = frame.seq
        stats = cam.stats()
    assert max(behind) <= 3, behind
    assert min(behind) >= 0, behind
    assert 20.0 <= stats["fps"] <= 40.0
    assert stats["superseded"] > 30  # frames were replaced, not queued
    assert stats["width"] == 320 and stats["height"] == 240
    assert stats["bytes"] > 0 and stats["dropped_parts"] == 0


def test_latest_returns_only_newer_frames_and_times_out(camera30: MjpegServer) -> None:
    with MjpegSource(camera30.url, timeout=2.0) as cam:
        a = cam.latest(timeout=3.0)
        b = cam.latest(timeout=1.0)
        assert b.seq > a.seq and b.received >= a.received
        assert b.jpeg is not None and b.captured is not None
    with pytest.raises(CameraError, match="closed"):
        cam.latest(timeout=0.1)


def test_recovers_after_dropped_connection(camera30: MjpegServer) -> None:
    with MjpegSource(camera30.url, timeout=2.0, reconnect_delay=0.05) as cam:
        cam.latest(timeout=3.0)
        for _ in range(3):
            assert camera30.drop_clients() >= 1
            time.sleep(0.1)
            frame = cam.latest(timeout=2.0)
            assert read_seq(frame.image) >= camera30.stats()["frames"] - 3
        assert wait_until(lambda: cam.stats()["reconnects"] >= 3, 2.0), cam.stats()


def test_recovers_after_server_refuses_for_a_while() -> None:
    srv = MjpegServer(seq_image, fps=30.0).start()
    try:
        with MjpegSource(
            srv.url, timeout=1.0, reconnect_delay=0.05, max_reconnect_delay=0.3
        ) as cam:
            cam.latest(timeout=3.0)
            srv.stop()
            t_down = time.monotonic()
            with pytest.raises(CameraError) as info:
                while time.monotonic() - t_down < 3.0:  # drain what was in flight
                    cam.latest(timeout=0.8)
            assert "last error" in str(info.value)
            assert wait_until(lambda: cam.stats()["connect_failures"] >= 2, 3.0)
            assert "refused" in (cam.stats()["last_error"] or "").lower()
            with pytest.raises(CameraError, match="(?i)connection refused"):
                cam.latest(timeout=0.2)
            srv.start()  # same port
            t_up = time.monotonic()
            frame = cam.latest(timeout=3.0)
            assert time.monotonic() - t_up < 1.5
            assert read_seq(frame.image) >= 1
            assert cam.stats()["reconnects"] >= 1
    finally:
        srv.stop()


def _hostile_script(conn: socket.socket, index: int, stop: threading.Event) -> None:
    conn.sendall(STREAM_HEAD)
    rng = np.random.default_rng(index)
    seq = 1
    for _ in range(40):
        if stop.is_set():
            return
        good = jpeg_of(seq)
        kind = seq % 4
        if kind == 1:
            conn.sendall(part(rng.bytes(3000)))  # a part of random bytes
        elif kind == 2:
            conn.sendall(part(good[: len(good) // 2], length=len(good)))  # truncated part
        elif kind == 3:
            conn.sendall(rng.bytes(2000).replace(b"--frame", b""))  # junk between parts
        conn.sendall(part(good, content_length=(seq % 2 == 0)))
        seq += 1
        time.sleep(0.01)
    stop.wait(5.0)


def test_hostile_parts_are_dropped_and_good_frames_pass() -> None:
    with ScriptedServer(_hostile_script) as srv, MjpegSource(srv.url, timeout=2.0) as cam:
        seen = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and (not seen or seen[-1] < 40):
            try:
                frame = cam.latest(timeout=1.0)
            except CameraError:
                break
            seen.append(read_seq(frame.image))
        stats = cam.stats()
    assert seen and seen[-1] == 40, seen
    assert seen == sorted(seen) and all(1 <= s <= 40 for s in seen)
    assert stats["dropped_parts"] >= 15  # 10 random + 10 truncated
    assert stats["junk_bytes"] > 10_000
    assert stats["reconnects"] == 0


def _gigabyte_script(conn: socket.socket, index: int, stop: threading.Event) -> None:
    conn.sendall(STREAM_HEAD + part(jpeg_of(1)))
    # a part that claims 1 GB, followed by 24 MB of data, then good frames again
    conn.sendall(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: 1000000000\r\n\r\n")
    block = b"\xab" * 65536
    for _ in range(384):
        if stop.is_set():
            return
        conn.sendall(block)
    # a part without Content-Length that never ends within max_frame_bytes
    conn.sendall(b"\r\n--frame\r\nContent-Type: image/jpeg\r\n\r\n\xff\xd8")
    for _ in range(64):
        conn.sendall(block)
    conn.sendall(b"\r\n")
    send_frames(conn, stop, 2, 10, fps=100.0)
    stop.wait(5.0)


def test_part_claiming_a_gigabyte_keeps_memory_low() -> None:
    tracemalloc.start()
    try:
        with ScriptedServer(_gigabyte_script) as srv:
            with MjpegSource(srv.url, timeout=3.0, max_frame_bytes=1_000_000) as cam:
                first = cam.latest(timeout=3.0)
                assert read_seq(first.image) == 1
                tracemalloc.reset_peak()
                base, _ = tracemalloc.get_traced_memory()
                last = 0
                deadline = time.monotonic() + 10.0
                while last < 11 and time.monotonic() < deadline:
                    last = read_seq(cam.latest(timeout=5.0).image)
                _, peak = tracemalloc.get_traced_memory()
                stats = cam.stats()
    finally:
        tracemalloc.stop()
    assert last == 11
    assert stats["bytes"] > 28_000_000
    assert stats["dropped_parts"] >= 2
    # 24 MB claimed-1-GB part + 4 MB unterminated part went by; buffered at most ~1 MB of it
    assert peak - base < 3_000_000, f"peak traced memory grew by {(peak - base) / 1e6:.1f} MB"


def _stall_script(conn: socket.socket, index: int, stop: threading.Event) -> None:
    conn.sendall(STREAM_HEAD)
    if index == 0:
        send_frames(conn, stop, 1, 3)
        stop.wait(10.0)  # keep the connection open, send nothing
        return
    send_frames(conn, stop, 1000, 200)


def test_stalled_stream_is_reconnected() -> None:
    with ScriptedServer(_stall_script) as srv:
        with MjpegSource(srv.url, timeout=0.5, reconnect_delay=0.05) as cam:
            t0 = time.monotonic()
            value = 0
            while value < 1000 and time.monotonic() - t0 < 5.0:
                try:
                    value = read_seq(cam.latest(timeout=0.5).image)
                except CameraError as exc:
                    assert "stalled" in str(exc) or "no new frame" in str(exc)
            elapsed = time.monotonic() - t0
            stats = cam.stats()
    assert value >= 1000
    assert elapsed < 3.0
    assert stats["reconnects"] >= 1
    assert srv.connections >= 2


def _junk_forever(conn: socket.socket, index: int, stop: threading.Event) -> None:
    conn.sendall(STREAM_HEAD)
    if index == 0:
        deadline = time.monotonic() + 10.0
        while not stop.is_set() and time.monotonic() < deadline:
            conn.sendall(b"\x00" * 1000)  # bytes arrive, but never a frame
            time.sleep(0.01)
        return
    send_frames(conn, stop, 500, 200)


def test_stream_of_junk_without_frames_is_reconnected() -> None:
    with ScriptedServer(_junk_forever) as srv, MjpegSource(srv.url, timeout=0.3) as cam:
        frame = cam.latest(timeout=4.0)
        assert read_seq(frame.image) >= 500
        assert "no complete frame" in (cam.stats()["last_error"] or "")


def test_close_interrupts_a_blocked_read() -> None:
    with ScriptedServer(_stall_script) as srv:
        cam = MjpegSource(srv.url, timeout=5.0)
        cam.latest(timeout=3.0)
        time.sleep(0.3)  # now blocked in a read of a silent connection
        t0 = time.monotonic()
        cam.close()
        assert time.monotonic() - t0 < 1.0
        assert not cam._thread.is_alive()


# -- credentials -----------------------------------------------------------------------------

SECRET = "pa55-Wörd:x@y"


@pytest.fixture
def auth_camera() -> Iterator[MjpegServer]:
    with MjpegServer(seq_image, fps=30.0, auth=("op", SECRET)) as srv:
        yield srv


def _userinfo_url(srv: MjpegServer, user: str, password: str) -> str:
    from urllib.parse import quote

    return srv.url.replace("http://", f"http://{quote(user)}:{quote(password, safe='')}@")


def test_basic_auth_from_url_argument_and_environment(
    auth_camera: MjpegServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    url = _userinfo_url(auth_camera, "op", SECRET)
    with MjpegSource(url, timeout=2.0) as cam:
        cam.latest(timeout=3.0)
        assert SECRET not in repr(cam) and SECRET not in str(cam.stats())
        assert "***@" in cam.url
    with MjpegSource(auth_camera.url, timeout=2.0, auth=("op", SECRET)) as cam:
        cam.latest(timeout=3.0)
    monkeypatch.setenv("CABLEREF_CAMERA_USER", "op")
    monkeypatch.setenv("CABLEREF_CAMERA_PASSWORD", SECRET)
    with MjpegSource(auth_camera.url, timeout=2.0) as cam:
        cam.latest(timeout=3.0)


def test_wrong_credentials_give_a_clear_error_without_the_password(
    auth_camera: MjpegServer, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("CABLEREF_CAMERA_USER", raising=False)
    monkeypatch.delenv("CABLEREF_CAMERA_PASSWORD", raising=False)
    wrong = "not-the-" + SECRET
    caplog.set_level(logging.DEBUG)
    url = _userinfo_url(auth_camera, "op", wrong)
    with MjpegSource(url, timeout=2.0) as cam:
        t0 = time.monotonic()
        with pytest.raises(CameraError) as info:
            cam.latest(timeout=3.0)
        assert time.monotonic() - t0 < 2.0  # fails at once, does not wait for the timeout
        text = str(info.value)
        for leak in (text, repr(cam), str(cam.stats()), caplog.text):
            assert wrong not in leak and "not-the-" not in leak
        assert "401" in text and "refused the credentials" in text
    with MjpegSource(auth_camera.url, timeout=2.0) as cam:
        with pytest.raises(CameraError, match="requires credentials.*CABLEREF_CAMERA_USER"):
            cam.latest(timeout=3.0)


def test_digest_auth() -> None:
    realm, nonce, user, password = "cam", "abc123", "op", SECRET
    requests: list[str] = []

    def script(conn: socket.socket, index: int, stop: threading.Event) -> None:
        m = re.search(rb"(?im)^authorization:[ \t]*(.+?)\r$", srv.requests.get(index, b""))
        auth = m.group(1).decode() if m else ""
        requests.append(auth)
        if not auth.startswith("Digest "):
            conn.sendall(
                b"HTTP/1.0 401 Unauthorized\r\nContent-Length: 0\r\nConnection: close\r\n"
                + f'WWW-Authenticate: Digest realm="{realm}", nonce="{nonce}", qop="auth", '
                f"algorithm=MD5\r\n\r\n".encode()
            )
            return
        fields = dict(re.findall(r'(\w+)="?([^",]+)"?', auth[7:]))
        ha1 = hashlib.md5(f"{user}:{realm}:{password}".encode()).hexdigest()
        ha2 = hashlib.md5(f"GET:{fields['uri']}".encode()).hexdigest()
        expect = hashlib.md5(
            f"{ha1}:{nonce}:{fields['nc']}:{fields['cnonce']}:auth:{ha2}".encode()
        ).hexdigest()
        if fields.get("response") != expect:
            conn.sendall(b"HTTP/1.0 401 Unauthorized\r\nContent-Length: 0\r\n\r\n")
            return
        conn.sendall(STREAM_HEAD)
        send_frames(conn, stop, 1, 100)

    srv = ScriptedServer(script)
    try:
        with MjpegSource(srv.url, timeout=2.0, auth=(user, password)) as cam:
            assert read_seq(cam.latest(timeout=3.0).image) >= 1
        assert any(r.startswith("Digest ") for r in requests)
        assert not any(r.startswith("Basic ") for r in requests)
    finally:
        srv.close()


def test_snapshot_url_is_polled(camera30: MjpegServer) -> None:
    with MjpegSource(camera30.snapshot_url, timeout=2.0) as cam:
        seqs = [read_seq(cam.latest(timeout=2.0).image) for _ in range(5)]
    assert seqs == sorted(seqs) and seqs[-1] > seqs[0]


def test_bad_arguments() -> None:
    with pytest.raises(CameraError, match="url"):
        MjpegSource("rtsp://admin:pw@cam/stream")
    try:
        MjpegSource("ftp://admin:hunter2@cam/x")
    except CameraError as exc:
        assert "hunter2" not in str(exc)
    with pytest.raises(CameraError, match="timeout"):
        MjpegSource("http://127.0.0.1:9/", timeout=0)
    with pytest.raises(CameraError, match="max_frame_bytes"):
        MjpegSource("http://127.0.0.1:9/", max_frame_bytes=10)


def test_query_string_credentials_stay_out_of_logs_and_stats(
    camera30: MjpegServer, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG)
    url = camera30.url + "?user=op&pwd=Qu3rySecr3t&res=hd"
    with MjpegSource(url, timeout=2.0) as cam:
        cam.latest(timeout=3.0)
        assert "Qu3rySecr3t" not in repr(cam) + str(cam.stats()) + cam.url
    camera30.stop()
    time.sleep(0.3)
    assert any("HTTP Request" in r.getMessage() for r in caplog.records)  # httpx did log the URL
    assert "Qu3rySecr3t" not in caplog.text
