"""The simulated PLC judged by an ADS client that is not pyads: ``rust/cableref-adsprobe`` (the
``ads`` crate from crates.io, an independent AMS/ADS implementation) against ``cableref sim
serve``. Everything the probe knows of the interface comes from the PLC's symbol and data-type
upload; it prints what it saw as one JSON object, checked here."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from cableref.plc.interface import INTERFACE_VERSION, CableRefCommand, CableRefStatus
from conftest import IPANEMA

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.ads, pytest.mark.cli, pytest.mark.slow]
#: Not the default: the probe's wrong net id is 127.0.0.1.1.1 then some other.
NET_ID = "192.168.7.20.1.1"


def _build_probe() -> Path:
    """Build the probe with cargo (the workspace's CARGO_TARGET_DIR, debug: cheap once the
    workspace's tests built its dependencies) and return the executable."""
    cargo = shutil.which("cargo")
    if cargo is None:
        pytest.skip("cargo is not installed: the independent ADS client is a Rust binary")
    out = subprocess.run(
        [cargo, "build", "-q", "-p", "cableref-adsprobe", "--message-format=json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env=os.environ.copy(),
    )
    assert out.returncode == 0, out.stderr[-3000:]
    for line in out.stdout.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("executable"):
            if msg["target"]["name"] == "cableref-adsprobe":
                return Path(msg["executable"])
    raise AssertionError("cargo built no cableref-adsprobe executable")


@pytest.fixture(scope="module")
def probe() -> dict[str, Any]:
    exe = _build_probe()
    t0 = time.monotonic()
    serve = subprocess.Popen(
        [sys.executable, "-m", "cableref", "sim", "serve", "--robot", str(IPANEMA), "--json"]
        + ["--ams-net-id", NET_ID],  # the cell's: any other, the default too, is refused
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
    )
    try:
        assert serve.stdout is not None
        info = json.loads(serve.stdout.readline())  # printed once it listens (issue 23, item 6)
        assert info["ams_net_id"] == NET_ID
        ready_s = time.monotonic() - t0
        assert serve.poll() is None, "sim serve printed its address only once it stopped"
        run = subprocess.run(
            [str(exe), "--addr", f"{info['ip_address']}:{info['tcp_port']}"]
            + ["--net-id", info["ams_net_id"], "--ams-port", str(info["ams_port"])],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        serve.send_signal(signal.SIGINT)
        try:
            serve.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            serve.kill()
            serve.communicate()
    report: dict[str, Any] = json.loads(run.stdout)
    assert run.returncode == 0, report.get("error", run.stderr)
    report["ready_s"] = ready_s
    return report


def test_device_info_and_state_as_twincat(probe: dict[str, Any]) -> None:
    # 24 bytes: the crate decodes a 16-byte name field after the version
    assert probe["device_info"] == {"name": "Plc30 App", "major": 3, "minor": 1, "build": 4024}
    assert probe["state"] == "Run"


def test_the_router_refuses_a_wrong_net_id_and_port(probe: dict[str, Any]) -> None:
    assert probe["wrong_net_id"] == 0x7  # target machine not found
    assert probe["local_net_id"] == 0x7  # 127.0.0.1.1.1 is not the cell's net id here
    assert probe["wrong_port"] == 0x6  # target port not found


def test_the_symbol_upload_has_the_real_types_and_places(probe: dict[str, Any]) -> None:
    symbols = {s["name"]: s for s in probe["symbols"]}
    assert list(symbols) == [
        "GVL_CableRef.stCommand",
        "GVL_CableRef.stStatus",
        "GVL_CableRef.stPcHeartbeat",
        "GVL_CableRef.nInterfaceVersion",
    ]
    assert {s["group"] for s in symbols.values()} == {0x4040}
    st = symbols["GVL_CableRef.stStatus"]
    assert st["type"] == "ST_CableRefStatus" and st["size"] == 344 and st["base_type"] == 65
    assert symbols["GVL_CableRef.nInterfaceVersion"]["type"] == "UDINT"
    assert symbols["GVL_CableRef.nInterfaceVersion"]["base_type"] == 19  # ADST_UINT32
    offsets = sorted((s["offset"], s["size"]) for s in symbols.values())
    assert all(a + n <= b for (a, n), (b, _) in zip(offsets, offsets[1:], strict=False))
    assert {"ST_CableRefCommand", "E_CableRefState", "ARRAY [0..479] OF LREAL"} <= set(
        probe["types"]
    )
    # the probe wrote every command through the uploaded member offsets: sizes as the PC's
    assert probe["command_size"] == len(bytes(CableRefCommand()))
    assert probe["status_size"] == len(bytes(CableRefStatus()))


def test_handles_sum_read_and_lengths(probe: dict[str, Any]) -> None:
    a, b = probe["member_heartbeat"]  # `gvl_cableref.ststatus.HEARTBEAT`: a member's handle
    assert b > a
    # one sum read (0xF083): the status by handle, the member by handle, 0x4040 by offset
    hb = probe["sum_read_heartbeats"]
    assert len(hb) == 3 and len(set(hb)) == 1 and hb[0] >= b
    assert probe["read_5_of_4"] == 0x705 and probe["write_9_of_8"] == 0x705
    assert probe["unknown_symbol"] == 0x710


def test_notifications_and_their_deletion(probe: dict[str, Any]) -> None:
    cyclic = probe["notification_cyclic"]
    assert cyclic["count"] >= 10 and cyclic["increasing"]
    assert cyclic["after_delete"] == 0
    # the initial value (the interface version), then no change
    assert probe["notification_on_change"] == [INTERFACE_VERSION]
    assert probe["delete_twice"] == 0x714  # notification handle invalid


def test_handshake_claim_move_release(probe: dict[str, Any]) -> None:
    assert probe["claim"]["ack_result"] == 0 and probe["claim"]["owner_id_is_ours"]
    move = probe["move"]
    assert move["ack_result"] == 0 and move["error_id"] == 0
    assert move["state"] == 2  # DONE
    assert move["ring_read"] == move["total_count"] == 501  # 0.5 s at 1 ms
    assert abs(move["dx_mm"] - 5.0) < 1e-6
    assert probe["release"] == 0


def test_stop_stops_the_cycle_and_run_resumes(probe: dict[str, Any]) -> None:
    assert probe["stop_run"] == {"stopped": "Stop", "still": True, "running": "Run", "moves": True}
