"""Cost of one simulated PLC cycle: the shipped FB_CableRefBridge translated from its Structured
Text (what SimulatedPlc runs), idle and while it consumes a streamed move, and the cost of
latching one 60-sample chunk; with ``--python-copy REV``, the same for the Python copy of the
logic that simplc.py held at git revision REV (before the ST ran). No ADS: the cycles are called
directly. Prints one JSON object.

    python benches/bench_simplc.py [--python-copy a1121b0]
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

import cableref as cr
from cableref.plc import RecordingPlant, SimulatedPlc
from cableref.plc.interface import SYM_COMMAND, CableRefCommand, Command

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robots" / "ipanema3.toml"


def _chunk(robot: cr.Robot, seq: int, start: int, total: int) -> bytes:
    c = CableRefCommand()
    c.head = c.tail = seq
    c.command = Command.MOVE_CABLES
    c.n_cables = robot.n_cables
    c.client_id = 1  # the first command claims the PLC; the later ones are the owner's
    c.total_count, c.chunk_start, c.chunk_count = total, start, 60
    c.setpoints[:480] = np.tile(robot.ik(np.zeros(6)), 60).tolist()
    return bytes(c)


def _us(seconds: float, n: int) -> float:
    return round(seconds / n * 1e6, 2)


def bench_st(robot: cr.Robot, n: int) -> dict[str, float]:
    t0 = time.perf_counter()
    plc = SimulatedPlc(robot, RecordingPlant(robot.ik(np.zeros(6))), heartbeat_timeout_s=60.0)
    startup = time.perf_counter() - t0
    t = time.perf_counter()
    plc.step(n)
    idle = time.perf_counter() - t
    total, seq, latch = 60 * 40, plc.status().seq_ack, 0.0
    for k in range(0, total, 60):  # latch 40 chunks (each followed by consuming cycles)
        seq += 1
        plc.write(SYM_COMMAND, _chunk(robot, seq, k, total))
        t = time.perf_counter()
        plc.step(1)
        latch += time.perf_counter() - t
        plc.step(20)
    t = time.perf_counter()
    plc.step(1000)  # consuming the ring
    moving = time.perf_counter() - t
    return {
        "startup_s": round(startup, 2),
        "idle_cycle_us": _us(idle, n),
        "moving_cycle_us": _us(moving, 1000),
        "chunk_latch_cycle_us": _us(latch, 40),
    }


def bench_python_copy(robot: cr.Robot, rev: str, n: int) -> dict[str, float]:
    code = subprocess.run(
        ["git", "show", f"{rev}:python/cableref/plc/simplc.py"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    mod = types.ModuleType("simplc_python_copy")
    sys.modules[mod.__name__] = mod  # its dataclasses look their module up
    exec(compile(code, f"simplc@{rev}", "exec"), mod.__dict__)  # noqa: S102 - our own history
    plant = RecordingPlant(robot.ik(np.zeros(6)))
    logic = mod._Logic(robot, plant, np.zeros(6), 1)  # noqa: SLF001 - the old internals
    raw = bytes(CableRefCommand())

    def cycles(k: int) -> None:
        for _ in range(k):
            logic.cycles += 1
            logic.check_mailbox(raw)
            logic.step_motion()

    t = time.perf_counter()
    cycles(n)
    idle = time.perf_counter() - t
    total, latch = 60 * 40, 0.0
    for k in range(0, total, 60):
        raw = _chunk(robot, logic.st.seq_ack + 1, k, total)
        t = time.perf_counter()
        cycles(1)
        latch += time.perf_counter() - t
        cycles(20)
    t = time.perf_counter()
    cycles(1000)
    moving = time.perf_counter() - t
    return {
        "idle_cycle_us": _us(idle, n),
        "moving_cycle_us": _us(moving, 1000),
        "chunk_latch_cycle_us": _us(latch, 40),
    }


def main() -> None:
    robot = cr.Robot.from_toml(ROBOT)
    n = 20000
    out: dict[str, object] = {"what": "one simulated PLC cycle, IPAnema 3 (8 cables)"}
    out["structured_text"] = bench_st(robot, n)
    if "--python-copy" in sys.argv:
        rev = sys.argv[sys.argv.index("--python-copy") + 1]
        out[f"python_copy@{rev}"] = bench_python_copy(robot, rev, n)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
