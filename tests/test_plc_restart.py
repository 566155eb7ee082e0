"""Server restarts mid-move: a reconnect that resumes the stream, or a clean PlcError; never a
duplicate move. Each test owns its simulated PLC (port 48898, run serially)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import cableref as cr
from cableref.plc import AdsController, Command, RecordingPlant, SimulatedPlc, State

pytestmark = pytest.mark.ads


@pytest.fixture(scope="module")
def robot(ipanema: cr.Robot) -> cr.Robot:
    return ipanema


def _plant(robot: cr.Robot) -> RecordingPlant:
    return RecordingPlant(robot.ik(np.zeros(6)), keep_history=True)


@pytest.mark.slow
def test_router_restart_mid_stream_resumes(robot: cr.Robot) -> None:
    plant = _plant(robot)
    with SimulatedPlc(robot, plant, heartbeat_timeout_s=1.0) as plc:
        ctrl = AdsController.connect(
            robot, **plc.address, mode="cables", reconnect_window_s=3.0, ads_timeout_s=0.3
        )
        try:
            # 3 s: longer than the ring (2.048 s), so the stream still runs at the restart
            traj = cr.Trajectory(robot, np.zeros(6), [0.04, -0.03, 0, 0, 0, 0.01], duration=3.0)
            expected = traj.sample(0.001).lengths
            ctrl.move_along(traj)
            time.sleep(0.3)
            assert ctrl.status().ring_write < expected.shape[0]
            plc.restart_server(downtime_s=0.1)  # every connection dropped, PLC keeps running
            ctrl.wait_idle(10.0)
            assert ctrl.reconnects >= 1
            assert plc.status().ring_write == expected.shape[0]
            got = plant.take_history()
            assert np.array_equal(got, expected)  # none lost, none twice
            assert len(plc.moves_started) == 1
            starts = [c.chunk_start for c in plc.latched if c.command == Command.MOVE_CABLES]
            assert starts == sorted(set(starts))  # every chunk latched exactly once
            assert ctrl.status().state == State.DONE
        finally:
            ctrl.close()


def test_plc_reboot_mid_move_is_a_clean_error(robot: cr.Robot) -> None:
    plant = _plant(robot)
    plc = SimulatedPlc(robot, plant).start()
    ctrl = AdsController.connect(robot, **plc.address, mode="pose", reconnect_window_s=3.0)
    try:
        traj = cr.Trajectory(robot, np.zeros(6), [0.05, 0, 0, 0, 0, 0], duration=1.0)
        ctrl.move_along(traj)
        time.sleep(0.2)
        plc.stop()  # the PLC is gone with its state
        plc2 = SimulatedPlc(robot, _plant(robot)).start()  # a new boot on the same port
        try:
            t0 = time.monotonic()
            with pytest.raises(cr.PlcError, match="restarted"):
                ctrl.wait_idle(5.0)
            assert time.monotonic() - t0 < 5.0
            assert plc2.moves_started == []  # the move was not sent again
            with pytest.raises(cr.PlcError, match="restarted"):
                ctrl.move_along(cr.Trajectory(robot, np.zeros(6), np.zeros(6), duration=0.2))
            assert plc2.latched == []
        finally:
            ctrl.close()
            plc2.stop()
    finally:
        plc.stop()


def test_server_gone_for_good_fails_cleanly(robot: cr.Robot) -> None:
    plc = SimulatedPlc(robot, _plant(robot)).start()
    ctrl = AdsController.connect(
        robot, **plc.address, mode="cables", reconnect_window_s=0.5, ads_timeout_s=0.3
    )
    try:
        traj = cr.Trajectory(robot, np.zeros(6), [0.0, 0.05, 0, 0, 0, 0], duration=2.0)
        ctrl.move_along(traj)
        plc.stop()
        t0 = time.monotonic()
        with pytest.raises(cr.PlcError, match=r"127\.0\.0\.1"):
            ctrl.wait_idle(10.0)
        assert time.monotonic() - t0 < 5.0
    finally:
        ctrl.close()
        plc.stop()


def test_wrong_interface_version_is_refused_naming_both(robot: cr.Robot) -> None:
    from cableref.plc.interface import INTERFACE_VERSION

    old = INTERFACE_VERSION - 1  # the same sizes: only the version tells the layouts apart
    with SimulatedPlc(robot, _plant(robot), interface_version=old) as plc:
        with pytest.raises(cr.PlcError) as info:
            AdsController.connect(robot, **plc.address, timeout_s=1.0)
        msg = str(info.value)
        assert f"interface version {old}" in msg and f"version {INTERFACE_VERSION}" in msg
        assert plc.latched == []  # nothing was written


def test_a_taken_port_is_a_clean_error_after_the_bind_window(robot: cr.Robot) -> None:
    import socket

    with socket.socket() as s:  # someone else listens on the ADS port
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", 48898))
        s.listen(1)
        plc = SimulatedPlc(robot, _plant(robot), bind_timeout_s=0.3)
        t0 = time.monotonic()
        with pytest.raises(cr.PlcError, match=r"cannot listen on 127\.0\.0\.1:48898"):
            plc.start()
        waited = time.monotonic() - t0
        assert 0.3 <= waited < 2.0  # it retried for its window, then gave up


def test_a_new_boot_waits_for_a_port_freed_a_moment_later(robot: cr.Robot) -> None:
    import socket
    import threading

    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", 48898))
    s.listen(1)
    timer = threading.Timer(0.3, s.close)  # the old server lets go of the port shortly
    timer.start()
    try:
        with SimulatedPlc(robot, _plant(robot), bind_timeout_s=2.0) as plc:
            ctrl = AdsController.connect(robot, **plc.address, timeout_s=1.0)
            try:
                assert ctrl.status().state == State.IDLE
            finally:
                ctrl.close()
    finally:
        timer.join()
        s.close()


def test_a_client_connected_to_itself_on_the_port_is_named(robot: cr.Robot) -> None:
    import socket
    import struct

    # What a reconnect loop can do by chance: bound to 48898 and connected to 48898 (Linux
    # hands out ephemeral ports in 32768-60999). Here it is made on purpose.
    s = socket.socket()  # no SO_REUSEADDR, as a client's socket
    s.bind(("127.0.0.1", 48898))
    s.connect(("127.0.0.1", 48898))
    try:
        assert s.getpeername() == s.getsockname()
        with pytest.raises(cr.PlcError, match="connected to itself") as info:
            SimulatedPlc(robot, _plant(robot), bind_timeout_s=0.2).start()
        assert "ip_local_reserved_ports=48898" in str(info.value)
    finally:
        # a reset, not a close: no TIME_WAIT left to hold the port for the next test
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s.close()
    with SimulatedPlc(robot, _plant(robot)) as plc:
        assert plc.status().state == State.IDLE
