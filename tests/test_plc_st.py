"""The shipped Structured Text of FB_CableRefBridge, run cycle by cycle in the simulated PLC
without ADS (no port): the boundaries of the torn-write, heartbeat, ring, sequence, limits,
underrun and owner checks (a second client refused, the claim freed by RELEASE or the owner's
silence); single-token mutations of the FB, each killed by one of these scenarios; and the
translator's start-up error for a construct it cannot run."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from cableref.plc import PlcErrorId, RecordingPlant, SimulatedPlc, State
from cableref.plc.interface import (
    SYM_COMMAND,
    SYM_PC_HEARTBEAT,
    CableRefCommand,
    CableRefHeartbeat,
    CableRefStatus,
    Command,
    client_name,
)
from cableref.plc.project import default_project
from cableref.plc.st import StTranslationError

FB_FILE = Path("POUs") / "FB_CableRefBridge.TcPOU"


class Bench:
    """The FB in a simulated PLC, stepped by hand; the PC's side written straight into memory."""

    def __init__(self, robot: cr.Robot, project: Path | None = None) -> None:
        self.robot = robot
        self.plant = RecordingPlant(robot.ik(np.zeros(6)), keep_history=True)
        self.plc = SimulatedPlc(
            robot, self.plant, heartbeat_timeout_s=0.2, owner_timeout_s=0.5, project=project
        )
        self.beat = 0
        self.client = 1  # the client whose commands and heartbeat the bench writes

    @property
    def st(self) -> CableRefStatus:
        return self.plc.status()

    def run(self, n: int, beat: bool = True) -> None:
        """``n`` cycles; with ``beat`` the PC heartbeat of ``client`` changes every cycle."""
        for _ in range(n):
            if beat:
                self.beat += 1
                self.plc.write(SYM_PC_HEARTBEAT, bytes(CableRefHeartbeat(self.client, self.beat)))
            self.plc.step(1)

    def command(self, fill: Callable[[CableRefCommand], None], seq: int | None = None) -> bytes:
        cmd = CableRefCommand()
        cmd.n_cables = self.robot.n_cables
        cmd.client_id = self.client
        name = f"client {self.client}".encode()
        cmd.client_name[: len(name)] = list(name)
        fill(cmd)
        cmd.head = cmd.tail = self.st.seq_ack + 1 if seq is None else seq
        return bytes(cmd)

    def send(self, fill: Callable[[CableRefCommand], None], seq: int | None = None) -> None:
        self.plc.write(SYM_COMMAND, self.command(fill, seq))
        self.run(1)

    def chunk(self, lengths: np.ndarray, start: int, n: int) -> None:
        def fill(c: CableRefCommand) -> None:
            c.command = Command.MOVE_CABLES
            c.total_count = lengths.shape[0]
            c.chunk_start = start
            c.chunk_count = n
            c.setpoints[: n * self.robot.n_cables] = lengths[start : start + n].ravel().tolist()

        self.send(fill)


def _lengths(robot: cr.Robot, n: int) -> np.ndarray:
    return np.tile(robot.ik(np.zeros(6)), (n, 1))


# --- the scenarios (each raises AssertionError when the FB misbehaves) -------------------------
def torn_write_reported_after_exactly_20_cycles(b: Bench) -> None:
    seq = b.st.seq_ack + 1

    def fill(c: CableRefCommand) -> None:
        c.command = Command.HALT

    b.plc.write(SYM_COMMAND, b.command(fill, seq)[:100])  # head new, tail old
    b.run(19)
    assert b.st.state != State.ERROR and b.st.seq_ack == seq - 1
    b.run(1)
    assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.TORN_COMMAND
    assert b.st.error_seq == seq and b.st.seq_ack == seq - 1  # never latched
    b.send(lambda c: setattr(c, "command", Command.RESET), seq)  # the same number, complete
    assert b.st.seq_ack == seq and b.st.state == State.IDLE


def heartbeat_halts_after_exactly_the_timeout(b: Bench) -> None:
    start = np.zeros(6)

    def fill(c: CableRefCommand) -> None:
        c.command = Command.MOVE_POSE
        c.target_pose[:] = [0.02, 0, 0, 0, 0, 0]
        c.duration = 1.0

    b.send(fill)
    assert b.st.state == State.BUSY, PlcErrorId(b.st.error_id).name
    b.run(200, beat=False)  # HEARTBEAT_TIMEOUT_MS = 200 cycles of silence are allowed
    assert b.st.state == State.BUSY
    b.run(1, beat=False)
    assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.HEARTBEAT_LOST
    assert b.st.pose_valid and b.st.pose[0] > start[0]  # the CNC pose where it stopped


def short_cables_move_starts_below_prefill_and_ends(b: Bench) -> None:
    lengths = _lengths(b.robot, 50)  # fewer than PREFILL_SAMPLES: starts once all are in
    b.chunk(lengths, 0, 50)
    b.run(60)
    assert b.st.state == State.DONE and b.st.ring_read == 50
    assert b.plant.take_history().shape == (50, b.robot.n_cables)


def underrun_after_exactly_the_samples_received(b: Bench) -> None:
    lengths = _lengths(b.robot, 1000)
    b.plant.take_history()
    for start in range(0, 240, 60):
        b.chunk(lengths, start, 60)
    b.run(400)
    assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.UNDERRUN
    assert b.st.ring_read == 240
    assert b.plant.take_history().shape[0] == 240  # every sample received, none invented


def ring_accepts_up_to_its_capacity_then_overflows(b: Bench) -> None:
    lengths = _lengths(b.robot, 5000)
    sent = 0
    while b.st.state != State.ERROR and sent + 60 <= lengths.shape[0]:
        free = 2048 - (b.st.ring_write - b.st.ring_read)
        b.chunk(lengths, sent, 60)
        if b.st.state == State.ERROR:
            assert b.st.error_id == PlcErrorId.RING_OVERFLOW
            assert free < 60  # refused only when it does not fit
            return
        assert free >= 60
        sent += 60
    raise AssertionError(f"no overflow: {PlcErrorId(b.st.error_id).name}")


def bad_sequence_refused(b: Bench) -> None:
    seq = b.st.seq_ack + 2
    b.send(lambda c: setattr(c, "command", Command.HALT), seq)
    assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.BAD_SEQUENCE
    assert b.st.seq_ack == seq  # acknowledged as rejected
    b.send(lambda c: setattr(c, "command", Command.RESET))
    assert b.st.state == State.IDLE


def limits_are_inclusive_and_enforced(b: Bench) -> None:
    hi = float(b.robot.length_limits[3, 1])
    lengths = _lengths(b.robot, 10)
    lengths[5, 3] = hi  # exactly at the limit: allowed
    b.chunk(lengths, 0, 10)
    assert b.st.state == State.BUSY, PlcErrorId(b.st.error_id).name
    b.run(20)
    assert b.st.state == State.DONE
    lengths[5, 3] = hi + 1e-9
    b.chunk(lengths, 0, 10)
    assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.LIMITS


def _cmd(command: Command) -> Callable[[CableRefCommand], None]:
    def fill(c: CableRefCommand) -> None:
        c.command = command

    return fill


def _move_pose(dx: float, duration: float = 1.0) -> Callable[[CableRefCommand], None]:
    def fill(c: CableRefCommand) -> None:
        c.command = Command.MOVE_POSE
        c.target_pose[:] = [dx, 0, 0, 0, 0, 0]
        c.duration = duration

    return fill


def second_client_refused_and_the_owners_move_goes_on(b: Bench) -> None:
    b.send(_cmd(Command.CLAIM))
    assert b.st.owner_id == 1 and client_name(b.st.owner_name) == "client 1"
    assert b.st.ack_client == 1 and b.st.ack_result == PlcErrorId.NONE
    b.send(_move_pose(0.02, 0.5))
    assert b.st.state == State.BUSY
    before = b.st
    b.client = 2  # a second client: every command refused, whatever it says
    for command in (Command.CLAIM, Command.HALT, Command.RESET, Command.RELEASE):
        b.send(_cmd(command))
        st = b.st
        assert st.seq_ack == before.seq_ack + 1 and st.ack_client == 2, command
        assert st.ack_result == PlcErrorId.NOT_OWNER, command
        assert st.state == State.BUSY and st.error_id == PlcErrorId.NONE, command
        assert st.owner_id == 1 and st.move_seq == before.move_seq, command
        before = st
    b.send(_move_pose(0.05))
    assert b.st.ack_result == PlcErrorId.NOT_OWNER and b.st.move_seq == before.move_seq
    b.client = 1
    b.run(600)  # the owner's move runs to its end
    assert b.st.state == State.DONE and abs(b.st.pose[0] - 0.02) < 1e-9


def only_the_owners_heartbeat_keeps_its_move(b: Bench) -> None:
    b.send(_move_pose(0.02))  # the first command claims a free PLC
    assert b.st.owner_id == 1 and b.st.state == State.BUSY
    b.client = 2
    b.run(200)  # client 2 beats, the owner is silent: 200 cycles are allowed
    assert b.st.state == State.BUSY and b.st.owner_age == 200
    b.run(1)
    assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.HEARTBEAT_LOST


def claim_freed_after_exactly_the_owner_timeout(b: Bench) -> None:
    b.send(_cmd(Command.CLAIM))
    b.client = 2
    b.run(499)  # OWNER_TIMEOUT_MS = 500 cycles of the owner's silence keep the claim
    b.send(_cmd(Command.CLAIM))  # the 500th
    assert b.st.ack_result == PlcErrorId.NOT_OWNER and b.st.owner_id == 1
    b.run(1)
    assert b.st.owner_id == 0 and client_name(b.st.owner_name) == "" and b.st.owner_age == 0
    b.send(_cmd(Command.CLAIM))
    assert b.st.ack_result == PlcErrorId.NONE and b.st.owner_id == 2
    assert client_name(b.st.owner_name) == "client 2"


def release_halts_and_frees_the_claim(b: Bench) -> None:
    b.send(_cmd(Command.CLAIM))
    b.send(_move_pose(0.05))
    b.run(100)
    assert b.st.state == State.BUSY
    b.send(_cmd(Command.RELEASE))
    assert b.st.ack_result == PlcErrorId.NONE and b.st.owner_id == 0
    assert b.st.state == State.IDLE and b.st.pose_valid  # halted: nobody would watch it
    b.client = 2
    b.send(_move_pose(0.0, 0.3))  # a free PLC: the next client's first command claims it
    assert b.st.owner_id == 2 and b.st.state == State.BUSY


def set_pose_rereferences_only_while_nothing_moves(b: Bench) -> None:
    lengths = _lengths(b.robot, 400)
    for start in range(0, 240, 60):  # a streamed move past its prefill: the pose is unknown
        b.chunk(lengths, start, 60)
    b.run(5)
    assert b.st.state == State.BUSY and not b.st.pose_valid

    def set_pose(pose: list[float]) -> Callable[[CableRefCommand], None]:
        def fill(c: CableRefCommand) -> None:
            c.command = Command.SET_POSE
            c.target_pose[:] = pose

        return fill

    b.send(set_pose([0.001, 0, 0, 0, 0, 0]))  # refused while it moves (BUSY halts it)
    assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.BUSY
    assert not b.st.pose_valid
    b.send(set_pose([0.001, 0, 0, 0, 0, 0]))  # and in ERROR
    assert b.st.error_id == PlcErrorId.NOT_READY and not b.st.pose_valid
    b.send(lambda c: setattr(c, "command", Command.RESET))
    for bad in (float("nan"), 1000.0, -1000.0):
        b.send(set_pose([0, 0, 0, 0, bad, 0]))
        assert b.st.state == State.ERROR and b.st.error_id == PlcErrorId.BAD_POSE, bad
        assert not b.st.pose_valid
        b.send(lambda c: setattr(c, "command", Command.RESET))
    b.send(set_pose([0.001, 0, 0, 0, 999.0, 0]))
    assert b.st.state == State.IDLE and b.st.pose_valid
    assert list(b.st.pose) == [0.001, 0, 0, 0, 999.0, 0]


SCENARIOS = [
    torn_write_reported_after_exactly_20_cycles,
    heartbeat_halts_after_exactly_the_timeout,
    short_cables_move_starts_below_prefill_and_ends,
    underrun_after_exactly_the_samples_received,
    ring_accepts_up_to_its_capacity_then_overflows,
    bad_sequence_refused,
    limits_are_inclusive_and_enforced,
    second_client_refused_and_the_owners_move_goes_on,
    only_the_owners_heartbeat_keeps_its_move,
    claim_freed_after_exactly_the_owner_timeout,
    release_halts_and_frees_the_claim,
    set_pose_rereferences_only_while_nothing_moves,
]


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda f: f.__name__)
def test_shipped_fb(ipanema: cr.Robot, scenario: Callable[[Bench], None]) -> None:
    scenario(Bench(ipanema))


#: (what it breaks, the FB's text, its single-token mutation)
MUTATIONS = [
    (
        "torn-write comparison",
        "IF nHead <> GVL_CableRef.stCommand.tail",
        "IF nHead = GVL_CableRef.stCommand.tail",
    ),
    (
        "torn timeout bound",
        "nTornAge >= GVL_CableRefParams.TORN_TIMEOUT_MS",
        "nTornAge > GVL_CableRefParams.TORN_TIMEOUT_MS",
    ),
    (
        "heartbeat timeout check",
        "nBeatAge > GVL_CableRefParams.HEARTBEAT_TIMEOUT_MS",
        "nBeatAge >= GVL_CableRefParams.HEARTBEAT_TIMEOUT_MS",
    ),
    (
        "ring-overflow bound",
        "+ nCount - GVL_CableRef.stStatus.ring_read",
        "+ nCount + GVL_CableRef.stStatus.ring_read",
    ),
    (
        "sequence check",
        "<> GVL_CableRef.stStatus.seq_ack + 1 THEN",
        "<> GVL_CableRef.stStatus.seq_ack + 2 THEN",
    ),
    ("limits check", "fValue <= aLimitMax[c]", "fValue < aLimitMax[c]"),
    (
        "underrun check",
        "ring_read >= GVL_CableRef.stStatus.ring_write THEN",
        "ring_read > GVL_CableRef.stStatus.ring_write THEN",
    ),
    (
        "owner check",
        "AND GVL_CableRef.stCommand.client_id <> GVL_CableRef.stStatus.owner_id) THEN",
        "AND GVL_CableRef.stCommand.client_id = GVL_CableRef.stStatus.owner_id) THEN",
    ),
    (
        "owner's heartbeat only",
        "AND nLastPcClient = GVL_CableRef.stStatus.owner_id",
        "AND nLastPcClient <> GVL_CableRef.stStatus.owner_id",
    ),
    (
        "owner timeout bound",
        "nBeatAge > GVL_CableRefParams.OWNER_TIMEOUT_MS",
        "nBeatAge >= GVL_CableRefParams.OWNER_TIMEOUT_MS",
    ),
    (
        "refusal leaves the state",
        "IF eErr <> E_CableRefError.NOT_OWNER THEN",
        "IF eErr <> E_CableRefError.NONE THEN",
    ),
    # M_SetPose: a small method, so its mutants parse in about a second (the parse is per part)
    ("set-pose bound", "target_pose[n]) < 1000.0) THEN", "target_pose[n]) <= 1000.0) THEN"),
    (
        "set-pose while moving",
        "M_SetPose := E_CableRefError.BUSY; RETURN;",
        "M_SetPose := E_CableRefError.NONE; RETURN;",
    ),
    (
        "prefill bound",
        "MIN(GVL_CableRef.stStatus.total_count",
        "MAX(GVL_CableRef.stStatus.total_count",
    ),
]


def _mutated_project(tmp_path: Path, old: str, new: str) -> Path:
    shutil.copytree(default_project().parent, tmp_path / "CableRef")
    fb = tmp_path / "CableRef" / FB_FILE
    text = fb.read_text(encoding="utf-8")
    assert text.count(old) == 1, f"the mutation site {old!r} is not unique"
    fb.write_text(text.replace(old, new), encoding="utf-8")
    return tmp_path / "CableRef" / default_project().name


@pytest.mark.slow
@pytest.mark.parametrize(("what", "old", "new"), MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_mutation_is_killed(
    ipanema: cr.Robot, tmp_path: Path, what: str, old: str, new: str
) -> None:
    project = _mutated_project(tmp_path, old, new)
    killed_by = []
    for scenario in SCENARIOS:
        try:
            scenario(Bench(ipanema, project))
        except AssertionError:
            killed_by.append(scenario.__name__)
    assert killed_by, f"mutation of the {what} ({old!r} -> {new!r}) survived every scenario"


@pytest.mark.slow
def test_unsupported_construct_is_a_startup_error_naming_it(
    ipanema: cr.Robot, tmp_path: Path
) -> None:
    project = _mutated_project(
        tmp_path, "MIN(GVL_CableRef.stStatus.total_count", "EXPT(GVL_CableRef.stStatus.total_count"
    )
    fb_text = (project.parent / FB_FILE).read_text(encoding="utf-8")
    line = next(i for i, t in enumerate(fb_text.splitlines(), 1) if "EXPT(" in t)
    with pytest.raises(StTranslationError, match=rf"FB_CableRefBridge.TcPOU line {line}: .*EXPT"):
        SimulatedPlc(ipanema, project=project)
