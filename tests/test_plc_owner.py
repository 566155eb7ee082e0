"""Two clients, one PLC: the claim the PLC enforces (the shipped Structured Text run by the
simulated PLC, real pyads clients on loopback, port 48898; run under the ADS lock).

A second AdsController on a PLC that a live one holds is refused at connect, naming the owner,
before it writes anything, and the first one's move goes on unchanged, even when a command of
another client reaches the PLC; the claim is free again once the owner closes or its heartbeat
stops for OWNER_TIMEOUT_MS; the owner keeps it across a server restart; through the command
line, a second `cableref home` against `sim serve --cell` exits 2 with one line and sends
nothing. The FB's own owner checks are stepped cycle by cycle in tests/test_plc_st.py."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from cableref.plc import AdsController, AdsSettings, PlcErrorId, RecordingPlant, SimulatedPlc, State
from cableref.plc.interface import (
    OWNER_TIMEOUT_MS,
    CableRefCommand,
    Command,
    client_name,
)
from test_stop_path import (
    Served,
    ads_cell,
    cli_run,
    free_port,
    plc_status,
    recorded,  # noqa: F401 - the fixture: a homing cell with its target recorded
    wait_for,
    wait_port_free,
)

pytestmark = pytest.mark.ads


@pytest.fixture(scope="module")
def robot(ipanema: cr.Robot) -> cr.Robot:
    return ipanema


def _plant(robot: cr.Robot) -> RecordingPlant:
    return RecordingPlant(robot.ik(np.zeros(6)), keep_history=True)


@pytest.fixture
def plc(robot: cr.Robot) -> Iterator[SimulatedPlc]:
    wait_port_free()
    with SimulatedPlc(robot, _plant(robot), owner_timeout_s=0.5) as sim:
        yield sim


def _refused(robot: cr.Robot, plc: SimulatedPlc, owner: AdsController) -> str:
    """Connect a second controller; it must be refused naming ``owner``. Its message."""

    def others() -> int:  # the owner's own stream may latch a chunk meanwhile
        return sum(c.client_id != owner.client_id for c in plc.latched)

    n_latched = others()
    with pytest.raises(cr.PlcError) as info:
        AdsController.connect(robot, **plc.address, client_name="second pc pid 2")
    msg = str(info.value)
    assert f"{owner.client_name!r}" in msg and f"{owner.client_id:#010x}" in msg, msg
    assert "driven by another client" in msg and "NOT_OWNER" in msg, msg
    assert "\n" not in msg
    assert others() == n_latched  # refused before it wrote anything
    return msg


@pytest.mark.slow
def test_second_client_refused_naming_the_owner_and_the_move_goes_on(
    robot: cr.Robot, plc: SimulatedPlc
) -> None:
    assert isinstance(plc.plant, RecordingPlant)
    with AdsController.connect(
        robot, **plc.address, mode="cables", client_name="first pc pid 1"
    ) as a:
        st = a.status()
        assert st.owner_id == a.client_id and client_name(st.owner_name) == "first pc pid 1"
        plc.plant.take_history()
        # 2.5 s: longer than the ring (2.048 s), so the stream still runs while B tries
        traj = cr.Trajectory(robot, np.zeros(6), [0.03, -0.02, 0, 0, 0, 0.01], duration=2.5)
        expected = traj.sample(0.001).lengths
        a.move_along(traj)
        time.sleep(0.2)
        msg = _refused(robot, plc, a)
        print(msg)
        # a client that writes the mailbox anyway (no look at the status first): the PLC
        # refuses its HALT and changes nothing; A's stream, whose next number it took, goes on
        with AdsController.connect(robot, **plc.address, claim=False) as observer:
            rogue = CableRefCommand()
            rogue.command = Command.HALT
            rogue.n_cables = robot.n_cables
            rogue.client_id = 0x0BADC0DE
            rogue.head = rogue.tail = observer.status().seq_ack + 1
            observer.write_mailbox_bytes(bytes(rogue))
            wait_for(lambda: observer.status().ack_client == 0x0BADC0DE, 2.0, "the rogue latched")
            st = observer.status()
            assert st.ack_result == PlcErrorId.NOT_OWNER and st.state == State.BUSY
            assert st.owner_id == a.client_id
            with pytest.raises(cr.PlcError, match="only observes"):
                observer.reset()
        a.wait_idle(10.0)
        assert a.status().state == State.DONE
        assert np.array_equal(plc.plant.take_history(), expected)  # every set-point, once
        assert len(plc.moves_started) == 1
        mine = [c for c in plc.latched if c.client_id != 0x0BADC0DE]
        assert all(c.client_id == a.client_id for c in mine)
        assert [c.error_id for c in plc.latched if c.client_id == 0x0BADC0DE] == [
            PlcErrorId.NOT_OWNER
        ]
        np.testing.assert_allclose(a.commanded_pose(), traj.end, atol=1e-12)
    # closed: released, and the next client claims at once
    assert plc.status().owner_id == 0 and plc.latched[-1].command == Command.RELEASE
    with AdsController.connect(robot, **plc.address, client_name="second pc pid 2") as b:
        st = b.status()
        assert st.owner_id == b.client_id and client_name(st.owner_name) == "second pc pid 2"
        b.move_along(cr.Trajectory(robot, b.commanded_pose(), np.zeros(6), duration=0.3))
        b.wait_idle(5.0)


def test_claim_freed_once_the_owners_heartbeat_stops(robot: cr.Robot, plc: SimulatedPlc) -> None:
    a = AdsController.connect(robot, **plc.address)
    try:
        a.pause_heartbeat()  # a client that hangs (or died without closing)
        _refused(robot, plc, a)  # within the owner timeout (0.5 s here): still refused
        wait_for(lambda: plc.status().owner_id == 0, 2.0, "the claim freed")
        assert plc.status().owner_age == 0
        with AdsController.connect(robot, **plc.address) as b:
            assert b.status().owner_id == b.client_id
            # the old owner wakes up: it is refused now, naming the new one
            a.pause_heartbeat(False)
            start = a.commanded_pose()
            with pytest.raises(cr.PlcError, match=f"{b.client_id:#010x}"):
                a.move_along(cr.Trajectory(robot, start, start + 0.01, duration=0.3))
            assert plc.moves_started == [] and plc.status().owner_id == b.client_id
    finally:
        a.close()


def test_the_owner_keeps_its_claim_across_a_server_restart(
    robot: cr.Robot, plc: SimulatedPlc
) -> None:
    # the claim outlives an outage shorter than OWNER_TIMEOUT_MS (here 0.5 s of PLC time)
    with AdsController.connect(
        robot, **plc.address, reconnect_window_s=3.0, ads_timeout_s=0.3
    ) as a:
        plc.restart_server(downtime_s=0.2)  # every connection dropped, the PLC keeps running
        wait_for(lambda: a.reconnects >= 1, 5.0, "the owner reconnected")
        assert plc.status().owner_id == a.client_id
        _refused(robot, plc, a)
        start = a.commanded_pose()
        a.move_along(cr.Trajectory(robot, start, start + [0.02, 0, 0, 0, 0, 0], duration=0.3))
        a.wait_idle(5.0)
        assert a.status().state == State.DONE
        assert [c.command for c in plc.latched] == [Command.CLAIM, Command.MOVE_POSE]


def test_observer_reads_a_claimed_plc_and_sends_nothing(robot: cr.Robot, plc: SimulatedPlc) -> None:
    with AdsController.connect(robot, **plc.address) as a:
        with AdsController.connect(robot, **plc.address, claim=False) as watcher:
            time.sleep(0.2)  # its heartbeat thread runs, and writes nothing
            st = watcher.status()
            assert st.owner_id == a.client_id and client_name(st.owner_name) == a.client_name
            with pytest.raises(cr.PlcError, match="only observes"):
                watcher.reset()
        assert [c.command for c in plc.latched] == [Command.CLAIM]
        assert plc.status().owner_id == a.client_id  # the observer released nothing


def test_owner_timeout_is_longer_than_the_reconnect_window() -> None:
    import inspect

    window = inspect.signature(AdsSettings).parameters["reconnect_window_s"].default
    assert OWNER_TIMEOUT_MS / 1000 > window


# --- through the command line: a second `cableref home` -----------------------------------------


@pytest.mark.cli
@pytest.mark.slow
def test_cli_second_home_is_refused_in_one_line_and_sends_nothing(
    tmp_path: Path,
    recorded: Path,  # noqa: F811 - the fixture imported above
) -> None:
    from cableref.app.cell import load_cell

    port = free_port()
    cell = ads_cell(tmp_path, port, base=recorded)
    served = Served(tmp_path, recorded, port)
    try:
        robot = load_cell(cell).robot
        with AdsController.connect(robot, client_name="operator pc pid 7") as holder:
            before = holder.status()
            run_dir = tmp_path / "run"
            t0 = time.monotonic()
            res = cli_run(["home", "--cell", str(cell), "--out", str(run_dir)], tmp_path)
            took = time.monotonic() - t0
            assert res.returncode == 2, res.stderr
            lines = res.stderr.strip().splitlines()
            assert len(lines) == 1, res.stderr
            line = lines[0]
            assert line.startswith("error: connecting to the PLC at 127.0.0.1"), line
            assert "driven by another client, 'operator pc pid 7'" in line, line
            assert f"{holder.client_id:#010x}" in line, line
            assert not run_dir.exists()  # nothing measured, no run started
            after = holder.status()
            assert after.seq_ack == before.seq_ack  # it sent nothing
            assert after.ack_client == holder.client_id and after.owner_id == holder.client_id
            # `plc status` only reads: it works meanwhile, and names the owner
            st = plc_status(cell, tmp_path)
            assert st["owner"] == "operator pc pid 7" and st["owner_id"] == holder.client_id
            assert holder.status().seq_ack == before.seq_ack
            print(f"refused in {took:.2f} s: {line}")
        st = plc_status(cell, tmp_path)
        assert st["owner"] is None  # released at close
    finally:
        served.stop()
