"""The shipped Structured Text of FB_CableRefBridge, run cycle by cycle in the simulated PLC
without ADS (no port): the boundaries of the torn-write, heartbeat, ring, sequence, limits and
underrun checks; single-token mutations of the FB, each killed by one of these scenarios; and the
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
    CableRefStatus,
    Command,
)
from cableref.plc.project import default_project
from cableref.plc.stexec import StTranslationError

FB_FILE = Path("POUs") / "FB_CableRefBridge.TcPOU"


class Bench:
    """The FB in a simulated PLC, stepped by hand; the PC's side written straight into memory."""

    def __init__(self, robot: cr.Robot, project: Path | None = None) -> None:
        self.robot = robot
        self.plant = RecordingPlant(robot.ik(np.zeros(6)), keep_history=True)
        self.plc = SimulatedPlc(robot, self.plant, heartbeat_timeout_s=0.2, project=project)
        self.beat = 0

    @property
    def st(self) -> CableRefStatus:
        return self.plc.status()

    def run(self, n: int, beat: bool = True) -> None:
        """``n`` cycles; with ``beat`` the PC heartbeat changes every cycle."""
        for _ in range(n):
            if beat:
                self.beat += 1
                self.plc.write(SYM_PC_HEARTBEAT, self.beat.to_bytes(4, "little"))
            self.plc.step(1)

    def command(self, fill: Callable[[CableRefCommand], None], seq: int | None = None) -> bytes:
        cmd = CableRefCommand()
        cmd.n_cables = self.robot.n_cables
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
    while b.st.state != State.ERROR:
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


SCENARIOS = [
    torn_write_reported_after_exactly_20_cycles,
    heartbeat_halts_after_exactly_the_timeout,
    short_cables_move_starts_below_prefill_and_ends,
    underrun_after_exactly_the_samples_received,
    ring_accepts_up_to_its_capacity_then_overflows,
    bad_sequence_refused,
    limits_are_inclusive_and_enforced,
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
