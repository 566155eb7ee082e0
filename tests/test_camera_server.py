"""MjpegServer: endpoints, auth, sources, callbacks, delay, several clients, stop; CLI probe."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from _camera_fakes import read_seq, seq_image, wait_until
from cableref.base.errors import CameraError
from cableref.camera import FolderSource, MjpegServer, MjpegSource, decode_image

ROOT = Path(__file__).resolve().parents[1]


def test_port_zero_url_and_snapshot() -> None:
    srv = MjpegServer(seq_image, fps=30.0)
    with pytest.raises(CameraError, match="not started"):
        _ = srv.port
    with srv:
        assert srv.port > 0
        assert srv.url == f"http://127.0.0.1:{srv.port}/stream.mjpg"
        r = httpx.get(srv.snapshot_url, timeout=5.0)
        assert r.status_code == 200
        assert r.headers["content-type"] == "image/jpeg"
        assert float(r.headers["x-timestamp"]) > 1e9
        assert read_seq(decode_image(r.content)) >= 1
        assert httpx.get(srv.base_url + "/nothing", timeout=5.0).status_code == 404


def test_basic_auth_required() -> None:
    with MjpegServer(seq_image, fps=10.0, auth=("u", "p")) as srv:
        r = httpx.get(srv.snapshot_url, timeout=5.0)
        assert r.status_code == 401 and "Basic" in r.headers["www-authenticate"]
        assert httpx.get(srv.snapshot_url, auth=("u", "x"), timeout=5.0).status_code == 401
        assert httpx.get(srv.snapshot_url, auth=("u", "p"), timeout=5.0).status_code == 200


def test_serves_a_frame_source_and_several_clients(tmp_path: Path) -> None:
    for i in range(1, 6):
        cv2.imwrite(str(tmp_path / f"f{i}.jpg"), seq_image(i))
    with (
        FolderSource(str(tmp_path / "*.jpg"), loop=True) as folder,
        MjpegServer(folder, fps=50.0) as srv,
        MjpegSource(srv.url, timeout=2.0) as a,
        MjpegSource(srv.url, timeout=2.0) as b,
    ):
        sa = {read_seq(a.latest(timeout=2.0).image) for _ in range(8)}
        sb = {read_seq(b.latest(timeout=2.0).image) for _ in range(8)}
        assert sa <= {1, 2, 3, 4, 5} and sb <= {1, 2, 3, 4, 5}
        assert len(sa) >= 3 and len(sb) >= 3
        assert srv.clients == 2


def test_relay_of_one_mjpeg_source_and_fps_none() -> None:
    with (
        MjpegServer(seq_image, fps=30.0) as cam,
        MjpegSource(cam.url, timeout=2.0) as upstream,
        MjpegServer(upstream, fps=None) as relay,
        MjpegSource(relay.url, timeout=2.0) as down,
    ):
        frame = down.latest(timeout=3.0)
        time.sleep(0.3)
        frame = down.latest(timeout=2.0)
        assert cam.stats()["frames"] - read_seq(frame.image) <= 4


def test_delay_holds_frames_back() -> None:
    with MjpegServer(seq_image, fps=30.0, delay=0.5) as srv:
        with MjpegSource(srv.url, timeout=2.0) as cam:
            t0 = time.monotonic()
            cam.latest(timeout=3.0)
            assert time.monotonic() - t0 >= 0.4
            frame = cam.latest(timeout=2.0)
            behind = srv.stats()["frames"] - read_seq(frame.image)
            assert 10 <= behind <= 20, behind


def test_broken_callback_is_counted_and_stop_is_prompt() -> None:
    calls = {"n": 0}

    def flaky(seq: int) -> np.ndarray:
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            raise RuntimeError("render failed")
        return seq_image(seq)

    srv = MjpegServer(flaky, fps=60.0).start()
    with MjpegSource(srv.url, timeout=2.0) as cam:
        cam.latest(timeout=3.0)
        assert wait_until(lambda: srv.stats()["errors"] >= 2, 3.0)
        cam.latest(timeout=2.0)
        t0 = time.monotonic()
        srv.stop()
        assert time.monotonic() - t0 < 2.0
        assert wait_until(lambda: not cam.stats()["connected"], 2.0)
    srv.stop()  # idempotent


def test_bad_arguments() -> None:
    with pytest.raises(CameraError, match="fps"):
        MjpegServer(seq_image, fps=0.0)
    with pytest.raises(CameraError, match="fps"):
        MjpegServer(seq_image, fps=None)
    with pytest.raises(CameraError, match="boundary"):
        MjpegServer(seq_image, boundary="a b")


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    # the installed package (README test line), never the source tree: it has no _core there
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.cli
@pytest.mark.slow
def test_cli_probe_json_and_snapshot(tmp_path: Path) -> None:
    snap = tmp_path / "snap.jpg"
    with MjpegServer(seq_image, fps=30.0) as srv:
        r = _run_cli(
            "camera", "probe", srv.url, "--seconds", "1", "--json", "--snapshot", str(snap)
        )
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stdout.splitlines() if line.strip()]
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert 20.0 <= out["fps"] <= 40.0
    assert (out["width"], out["height"]) == (320, 240)
    assert out["reconnects"] == 0 and out["frames"] >= 20
    assert out["latency_s"] is not None and 0.0 <= out["latency_s"] < 0.5
    assert out["timeouts"] == 0
    assert read_seq(decode_image(snap.read_bytes())) >= 1


@pytest.mark.cli
def test_cli_probe_errors_without_password() -> None:
    with MjpegServer(seq_image, fps=30.0, auth=("op", "right")) as srv:
        url = srv.url.replace("http://", "http://op:Wr0ngPassw0rd@")
        r = _run_cli("camera", "probe", url, "--seconds", "1", "--timeout", "2")
    assert r.returncode == 2
    assert "401" in r.stderr and "error" in r.stderr
    assert "Wr0ngPassw0rd" not in r.stderr + r.stdout
    assert r.stdout.strip() == ""
