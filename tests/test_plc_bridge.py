"""The ADS bridge against the simulated PLC (pyads against its AMS/TCP server, port 48898).

One simulated PLC per module; every wait is bounded."""

from __future__ import annotations

import ctypes
import gc
import time
from collections.abc import Iterator

import numpy as np
import pytest

import cableref as cr
from cableref.plc import AdsController, PlcErrorId, RecordingPlant, SimulatedPlc, State
from cableref.plc.interface import CableRefCommand, Command

pytestmark = pytest.mark.ads


@pytest.fixture(scope="module")
def robot(ipanema: cr.Robot) -> cr.Robot:
    return ipanema


@pytest.fixture(scope="module")
def plc(robot: cr.Robot) -> Iterator[SimulatedPlc]:
    # the heartbeat timeout is 0.2 s: a full collection of the heap the tests before left
    # (the fast lane's order) must not pause the heartbeat thread that long
    gc.collect()
    gc.freeze()
    plant = RecordingPlant(robot.ik(np.zeros(6)), keep_history=True)
    try:
        with SimulatedPlc(robot, plant, heartbeat_timeout_s=0.2) as sim:
            yield sim
    finally:
        gc.unfreeze()


@pytest.fixture
def plant(plc: SimulatedPlc) -> RecordingPlant:
    assert isinstance(plc.plant, RecordingPlant)
    plc.plant.take_history()
    return plc.plant


def _controller(robot: cr.Robot, plc: SimulatedPlc, mode: str) -> AdsController:
    ctrl = AdsController.connect(robot, **plc.address, mode=mode, timeout_s=2.0)
    if ctrl.status().state == State.ERROR:
        ctrl.reset()
    return ctrl


@pytest.fixture
def pose_ctrl(robot: cr.Robot, plc: SimulatedPlc) -> Iterator[AdsController]:
    ctrl = _controller(robot, plc, "pose")
    yield ctrl
    ctrl.close()


@pytest.fixture
def cables_ctrl(robot: cr.Robot, plc: SimulatedPlc) -> Iterator[AdsController]:
    ctrl = _controller(robot, plc, "cables")
    yield ctrl
    ctrl.close()


def _offset(pose: np.ndarray, dx: float = 0.0, dy: float = 0.0, dc: float = 0.0) -> np.ndarray:
    return pose + np.array([dx, dy, 0.0, 0.0, 0.0, dc])


def test_controller_protocol(pose_ctrl: AdsController) -> None:
    from cableref.procedure.controller import Controller

    assert isinstance(pose_ctrl, Controller)
    assert pose_ctrl.is_idle()


def test_handshake_pose_move_acknowledged_once(
    pose_ctrl: AdsController, plc: SimulatedPlc, plant: RecordingPlant
) -> None:
    start = pose_ctrl.commanded_pose()
    before = pose_ctrl.status()
    n_latched, n_moves = len(plc.latched), len(plc.moves_started)
    traj = cr.Trajectory(pose_ctrl.robot, start, _offset(start, 0.02, dc=0.01), duration=0.3)
    pose_ctrl.move_along(traj)
    after = pose_ctrl.status()
    assert after.seq_ack == before.seq_ack + 1
    assert after.move_seq == after.seq_ack
    assert len(plc.latched) == n_latched + 1
    assert plc.latched[-1].command == Command.MOVE_POSE and plc.latched[-1].error_id == 0
    pose_ctrl.wait_idle(5.0)
    assert pose_ctrl.is_idle()
    assert pose_ctrl.status().state == State.DONE
    assert pose_ctrl.status().seq_ack == before.seq_ack + 1  # nothing sent twice
    assert plc.moves_started[n_moves:] == [(after.seq_ack, Command.MOVE_POSE)]
    np.testing.assert_allclose(pose_ctrl.commanded_pose(), traj.end, atol=1e-12)
    hist = plant.take_history()
    assert hist.shape == (len(traj.sample(0.001).t), pose_ctrl.robot.n_cables)
    np.testing.assert_allclose(hist[-1], pose_ctrl.robot.ik(traj.end), atol=1e-9)


def test_move_to_helper(pose_ctrl: AdsController) -> None:
    from cableref.procedure.controller import move_to

    target = _offset(pose_ctrl.commanded_pose(), dy=0.01)
    move_to(pose_ctrl, target, duration=0.2, timeout_s=5.0)
    np.testing.assert_allclose(pose_ctrl.commanded_pose(), target, atol=1e-12)


@pytest.mark.slow
def test_chunk_streaming_2s(
    cables_ctrl: AdsController, plc: SimulatedPlc, plant: RecordingPlant
) -> None:
    start = cables_ctrl.commanded_pose()
    traj = cr.Trajectory(cables_ctrl.robot, start, _offset(start, -0.05, 0.03), duration=2.0)
    expected = traj.sample(0.001).lengths
    n_latched = len(plc.latched)
    t0 = time.monotonic()
    cables_ctrl.move_along(traj)
    assert time.monotonic() - t0 < 0.5  # returns once accepted, streaming goes on
    assert not cables_ctrl.is_idle()
    cables_ctrl.wait_idle(10.0)
    elapsed = time.monotonic() - t0
    assert 1.9 < elapsed < 4.0  # consumed at 1 ms per set-point
    got = plant.take_history()
    assert got.shape == expected.shape
    assert np.array_equal(got, expected)  # exactly the sampled lengths, in order
    chunks = plc.latched[n_latched:]
    per_chunk = 480 // cables_ctrl.robot.n_cables
    assert [c.chunk_start for c in chunks] == list(range(0, expected.shape[0], per_chunk))
    assert all(c.error_id == 0 for c in chunks)
    st = cables_ctrl.status()
    assert st.state == State.DONE and st.ring_read == st.total_count == expected.shape[0]
    np.testing.assert_allclose(cables_ctrl.commanded_pose(), traj.end, atol=1e-12)


def test_halt_mid_cables_move_keeps_a_pose(
    cables_ctrl: AdsController, plant: RecordingPlant
) -> None:
    start = cables_ctrl.commanded_pose()
    traj = cr.Trajectory(cables_ctrl.robot, start, _offset(start, 0.05), duration=1.0)
    cables_ctrl.move_along(traj)
    time.sleep(0.4)
    cables_ctrl.halt()
    assert cables_ctrl.is_idle()
    n = plant.take_history().shape[0]
    assert 200 < n < 1001
    pose = cables_ctrl.commanded_pose()  # from the trajectory at the last consumed set-point
    np.testing.assert_allclose(
        cables_ctrl.robot.ik(pose), cables_ctrl.status().lengths_cmd[:8], atol=1e-9
    )
    # the next move plans from there and runs
    back = cr.Trajectory(cables_ctrl.robot, pose, start, duration=0.3)
    cables_ctrl.move_along(back)
    cables_ctrl.wait_idle(5.0)
    np.testing.assert_allclose(cables_ctrl.commanded_pose(), start, atol=1e-12)


def test_torn_write_not_latched_and_reported(pose_ctrl: AdsController, plc: SimulatedPlc) -> None:
    st = pose_ctrl.status()
    n_latched, n_moves = len(plc.latched), len(plc.moves_started)
    seq = st.seq_ack + 1
    cmd = CableRefCommand()
    cmd.head = cmd.tail = seq
    cmd.command = Command.MOVE_POSE
    cmd.n_cables = 8
    cmd.target_pose[:] = list(_offset(pose_ctrl.commanded_pose(), 0.01))
    cmd.duration = 0.2
    pose_ctrl.write_mailbox_bytes(bytes(cmd)[:100])  # a partial write: head new, tail old
    deadline = time.monotonic() + 2.0
    while pose_ctrl.status().state != State.ERROR:
        assert time.monotonic() < deadline, "torn command not reported"
        time.sleep(0.005)
    st = pose_ctrl.status()
    assert st.error_id == PlcErrorId.TORN_COMMAND and st.error_seq == seq
    assert st.seq_ack == seq - 1  # not latched
    assert len(plc.latched) == n_latched and len(plc.moves_started) == n_moves
    start = pose_ctrl.commanded_pose()
    with pytest.raises(cr.PlcError, match="TORN_COMMAND"):
        pose_ctrl.move_along(cr.Trajectory(pose_ctrl.robot, start, start, duration=0.2))
    pose_ctrl.reset()  # a complete command with the same sequence number is latched
    assert pose_ctrl.status().state == State.IDLE
    assert pose_ctrl.status().seq_ack == seq
    assert len(plc.moves_started) == n_moves


def test_heartbeat_loss_halts_and_bridge_says_so(
    pose_ctrl: AdsController, plc: SimulatedPlc, plant: RecordingPlant
) -> None:
    start = pose_ctrl.commanded_pose()
    traj = cr.Trajectory(pose_ctrl.robot, start, _offset(start, 0.05), duration=2.0)
    pose_ctrl.move_along(traj)
    time.sleep(0.1)
    pose_ctrl.pause_heartbeat()
    t0 = time.monotonic()
    with pytest.raises(cr.PlcError, match="HEARTBEAT_LOST"):
        pose_ctrl.wait_idle(3.0)
    assert time.monotonic() - t0 < 1.0
    n = plant.take_history().shape[0]
    assert n < 1000  # halted long before the end
    st = pose_ctrl.status()
    assert st.state == State.ERROR and st.pose_valid  # the CNC knows where it stopped
    pose_ctrl.pause_heartbeat(False)
    pose_ctrl.reset()
    assert pose_ctrl.status().state == State.IDLE
    assert plant.take_history().shape[0] == 0  # holds after the halt


def test_limits_refused_nothing_sent(pose_ctrl: AdsController, plc: SimulatedPlc) -> None:
    n_latched = len(plc.latched)
    start = pose_ctrl.commanded_pose()
    traj = cr.Trajectory(pose_ctrl.robot, start, _offset(start, 14.0), duration=1.0)
    with pytest.raises(cr.TrajectoryError):
        pose_ctrl.move_along(traj)
    off = cr.Trajectory(pose_ctrl.robot, _offset(start, 0.01), start, duration=0.5)
    with pytest.raises(cr.CablerefError, match="commanded pose"):
        pose_ctrl.move_along(off)
    assert len(plc.latched) == n_latched


def test_cables_limits_refused_nothing_sent(cables_ctrl: AdsController, plc: SimulatedPlc) -> None:
    n_latched = len(plc.latched)
    start = cables_ctrl.commanded_pose()
    traj = cr.Trajectory(cables_ctrl.robot, start, _offset(start, 14.0), duration=1.0)
    with pytest.raises(cr.TrajectoryError):
        cables_ctrl.move_along(traj)
    assert len(plc.latched) == n_latched


def test_plc_rejects_bad_chunk(cables_ctrl: AdsController, plc: SimulatedPlc) -> None:
    """A chunk out of sequence is acknowledged as an error, the bridge raises PlcError."""

    def fill(c: CableRefCommand) -> None:
        c.command = Command.MOVE_CABLES
        c.total_count = 100
        c.chunk_start = 60  # no move running: a gap
        c.chunk_count = 10

    with pytest.raises(cr.PlcError, match="CHUNK_GAP"):
        cables_ctrl._send(fill, "test chunk")
    cables_ctrl.reset()


def test_unreachable_plc_fails_in_time(robot: cr.Robot) -> None:
    t0 = time.monotonic()
    with pytest.raises(cr.PlcError, match=r"127\.0\.0\.2") as info:
        AdsController.connect(
            robot, ams_net_id="127.0.0.2.1.1", ams_port=851, ip_address="127.0.0.2", timeout_s=0.5
        )
    assert time.monotonic() - t0 < 3.0
    assert "connecting" in str(info.value)


def test_structure_sizes_on_the_server(pose_ctrl: AdsController) -> None:
    st, cmd = pose_ctrl.snapshot()  # one sum read
    assert st.boot_id != 0 and st.n_cables == 8
    assert ctypes.sizeof(cmd) == 3956
    assert cmd.head == cmd.tail == st.seq_ack
