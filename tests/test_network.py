"""The whole real I/O path on one machine: the simulated cell behind ADS (simulated PLC on port
48898) and MJPEG over HTTP (``cableref.sim.network``, ``sim serve --cell``, ``demo --network``).

Only one ADS test server can run at a time (port 48898): every test stops its server before it
returns. Timings are shortened through the test cell file (settle 0.6 s, window 1 s, camera delay
0.3 s) so that the wall-clock runs stay short.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from _records import records
from cableref.app.cell import PACKAGE_DATA, default_cell
from cableref.plc.interface import State
from cableref.procedure.records import NetworkRecord

pytestmark = pytest.mark.ads

SHORT = {
    "settle_s = 2.0": "settle_s = 0.6",
    "window_s = 2.5": "window_s = 1.0",
    "delay_s = 1.5": "delay_s = 0.3",
}


def short_cell(tmp_path: Path, scenario: str) -> Path:
    """The built-in cell of ``scenario`` with short settle / window / camera delay."""
    text = default_cell(scenario).read_text(encoding="utf-8")
    robot = (PACKAGE_DATA / "robots" / "ipanema3.toml").as_posix()
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{robot}"')
    data = (tmp_path / "data").as_posix()
    text = text.replace('data_dir = "cableref-data"', f'data_dir = "{data}"')
    for a, b in SHORT.items():
        assert a in text, a
        text = text.replace(a, b)
    p = tmp_path / f"{scenario}.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.slow
def test_network_homing_demo_converges_like_the_in_process_one(tmp_path: Path) -> None:
    from cableref.app.demo import DemoOptions, run_demo

    cell = short_cell(tmp_path, "homing")
    t0 = time.monotonic()
    net = run_demo(DemoOptions("homing", cell_file=cell, network=True, out=tmp_path / "net"))
    wall = time.monotonic() - t0
    local = run_demo(DemoOptions("homing", cell_file=cell, fast=True, out=tmp_path / "local"))
    assert set(net) == set(local)
    assert net["converged"], net["message"]
    assert net["status"] == "converged" and net["iterations"] >= 1
    assert net["error_before"] == local["error_before"]  # the same cell, the same drift
    after = np.array(net["error_after"]["position_mm"])
    assert np.linalg.norm(after) < 0.2
    assert max(abs(v) for v in net["error_after"]["orientation_deg"]) < 0.02
    # the wall clock ran: at least one settle and window per measurement
    assert net["sim_time_s"] >= (net["iterations"] + 1) * 1.0
    assert wall < 60.0
    (network,) = records(tmp_path / "net", NetworkRecord)
    assert network.camera_url.endswith("stream.mjpg")


@pytest.mark.slow
def test_network_facade_demo_in_cables_mode(tmp_path: Path) -> None:
    from cableref.app.demo import DemoOptions, run_demo

    cell = short_cell(tmp_path, "facade")
    s = run_demo(
        DemoOptions("facade", cell_file=cell, network=True, ads_mode="cables", out=tmp_path / "f")
    )
    assert s["converged"], s["message"]
    assert np.linalg.norm(s["error_after"]["position_mm"]) < 0.2


def test_serve_cell_moves_the_true_platform(tmp_path: Path) -> None:
    from cableref.app.cell import load_cell
    from cableref.base.clock import RealClock, VirtualClock
    from cableref.procedure.controller import move_to
    from cableref.sim.cell import SimCell
    from cableref.sim.network import serve_cell

    cfg = load_cell(short_cell(tmp_path, "homing"))
    with pytest.raises(Exception, match="virtual clock"):
        serve_cell(SimCell(cfg, VirtualClock()))
    cell = SimCell(cfg, RealClock())
    s = cfg.sim
    cmd = cell.place_true(np.r_[s.target_position_m, np.radians(s.target_orientation_deg)])
    x0 = cell.true_pose
    with serve_cell(cell) as net:
        controller, camera = net.connect(mode="pose")
        with controller, camera:
            np.testing.assert_allclose(controller.commanded_pose(), cmd, atol=1e-12)
            frame = camera.latest(timeout=10.0)
            assert (frame.width, frame.height) == tuple(cfg.camera.image_size)
            move_to(controller, cmd + [0.002, 0, 0, 0, 0, 0], limits=cfg.limits, timeout_s=10.0)
            assert controller.status().state == State.DONE
            moved = net.true_pose - x0
            assert abs(moved[0] - 0.002) < 2e-4 and np.abs(moved[1:3]).max() < 2e-4
            assert net.plant.count >= 200  # one set-point per 1 ms cycle
            # the history caught the end of the move: the camera renders the final pose
            # (to a micrometre: the PLC keeps cycling, and each cycle's least-squares settle
            # differs in the last digits; a missed end would be 2 mm off)
            np.testing.assert_allclose(
                cell.history.at(time.monotonic() + 10), net.true_pose, rtol=0, atol=1e-6
            )
    assert not net.plc._run.is_set()


def _read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    q: queue.Queue[str] = queue.Queue()
    assert proc.stdout is not None
    stdout = proc.stdout
    threading.Thread(target=lambda: q.put(stdout.readline()), daemon=True).start()
    try:
        return q.get(timeout=timeout_s)
    except queue.Empty:
        return ""


@pytest.mark.cli
@pytest.mark.slow
def test_sim_serve_cell_subprocess_serves_ads_and_mjpeg(tmp_path: Path) -> None:
    from cableref.app.cell import load_cell
    from cableref.camera.mjpeg import MjpegSource
    from cableref.plc import AdsController

    cell = short_cell(tmp_path, "homing")
    cfg = load_cell(cell)
    code = "from cableref.cli import main; main()"
    args = ["sim", "serve", "--cell", str(cell), "--seconds", "20", "--json"]
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        line = _read_line(proc, 30.0)
        assert line, f"no address printed; stderr: {proc.stderr.read() if proc.poll() else ''}"
        info = json.loads(line)
        assert info["tcp_port"] == 48898 and info["camera_url"].startswith("http://127.0.0.1:")
        ads = dict(info["ads"])
        controller = AdsController.connect(cfg.robot, **ads, timeout_s=5.0)
        camera = MjpegSource(info["camera_url"], timeout=5.0)
        with controller, camera:
            frame = camera.latest(timeout=10.0)
            assert (frame.width, frame.height) == tuple(cfg.camera.image_size)
            st = controller.status()
            assert st.state == State.IDLE and st.n_cables == cfg.robot.n_cables
            assert st.boot_id == info["boot_id"]
            pose = controller.commanded_pose()
            assert abs(pose[2] - cfg.sim.target_position_m[2]) < 0.02  # near the [sim] target
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)
