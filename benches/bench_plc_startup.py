"""Start-up of the simulated PLC, cold and warm, and its cost per 1 ms cycle.

Each start runs in a fresh process (imports included) with its own cache directory
(``XDG_CACHE_HOME``): cold, the first start (blark parses every file of the TwinCAT project and
the FB is translated); warm, the second (the translated project from the cache: no blark). Then
the cycle cost of that instance, idle and consuming a streamed move. With ``--serve``, also how
long ``cableref sim serve --json`` takes to print its address (it listens then) when warm: port
48898, so not while another ADS test runs (``flock /tmp/ads.lock``). Prints one JSON object.

    python benches/bench_plc_startup.py [--serve]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robots" / "ipanema3.toml"

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import cableref as cr
from cableref.plc import RecordingPlant, SimulatedPlc
from cableref.plc.interface import SYM_COMMAND, CableRefCommand, Command
t_import = time.perf_counter() - t0
robot = cr.Robot.from_toml(sys.argv[1])
t1 = time.perf_counter()
plc = SimulatedPlc(robot, RecordingPlant(robot.ik(np.zeros(6))), heartbeat_timeout_s=60.0)
t_plc = time.perf_counter() - t1
n = 2000
t = time.perf_counter(); plc.step(n); idle = (time.perf_counter() - t) / n
c = CableRefCommand()
c.head = c.tail = plc.status().seq_ack + 1
c.command, c.n_cables, c.client_id = Command.MOVE_CABLES, robot.n_cables, 1
c.total_count, c.chunk_start, c.chunk_count = 60, 0, 60
c.setpoints[:60 * robot.n_cables] = np.tile(robot.ik(np.zeros(6)), 60).tolist()
plc.write(SYM_COMMAND, bytes(c))
plc.step(1)
t = time.perf_counter(); plc.step(59); moving = (time.perf_counter() - t) / 59
cost = plc.fb.startup
print(json.dumps({
    "import_s": round(t_import, 3),
    "plc_s": round(t_plc, 3),
    "total_s": round(time.perf_counter() - t0 - idle * n - moving * 59, 3),
    "cached": cost.cached,
    "parsed_files": cost.parsed_files,
    "idle_cycle_us": round(idle * 1e6, 1),
    "moving_cycle_us": round(moving * 1e6, 1),
    "blark_imported": "blark" in sys.modules,
}))
"""


def _start(env: dict[str, str]) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(ROBOT)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return dict(json.loads(out.strip().splitlines()[-1]))


def _serve(env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cableref", "sim", "serve", "--robot", str(ROBOT)]
        + ["--seconds", "0.5", "--json"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    listening = time.perf_counter() - t0
    proc.communicate(timeout=60)
    assert line.startswith("{"), line
    return round(listening, 2)


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "XDG_CACHE_HOME": cache}
        result: dict[str, object] = {"cold": _start(env), "warm": _start(env)}
        if "--serve" in sys.argv:
            result["sim_serve_listening_warm_s"] = [_serve(env) for _ in range(3)]
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
