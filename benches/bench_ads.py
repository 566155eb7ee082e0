"""ADS bridge over loopback against the simulated PLC: set-point streaming (samples/s) and the
command round trip (write + acknowledgement, p50 / p99). Prints one JSON object.

    python benches/bench_ads.py [--quick]
"""

from __future__ import annotations

import ctypes
import json
import sys
import time
from pathlib import Path

import numpy as np

import cableref as cr
from cableref.plc import AdsController, RecordingPlant, SimulatedPlc
from cableref.plc.interface import CableRefCommand, Command, samples_per_chunk

ROBOT = Path(__file__).resolve().parents[1] / "examples" / "robots" / "ipanema3.toml"


def _stream(robot: cr.Robot, speed: float, duration: float) -> dict[str, float]:
    plant = RecordingPlant(robot.ik(np.zeros(6)))
    with SimulatedPlc(robot, plant, speed=speed, heartbeat_timeout_s=2.0) as plc:
        with AdsController.connect(robot, **plc.address, mode="cables") as ctrl:
            end = [0.05, -0.04, 0.02, 0.0, 0.0, 0.01]
            traj = cr.Trajectory(robot, np.zeros(6), end, duration=duration)
            n = len(traj.sample(0.001).t)
            t0 = time.perf_counter()
            ctrl.move_along(traj)
            ctrl._streaming.join(60.0)  # noqa: SLF001 - the bench times the stream itself
            t_stream = time.perf_counter() - t0
            ctrl.wait_idle(120.0)
            t_done = time.perf_counter() - t0
            assert plant.count == n, (plant.count, n)
            return {
                "samples": n,
                "plc_speed": speed,
                "stream_s": round(t_stream, 4),
                "samples_per_s": round(n / t_stream),
                "real_time_factor": round(n * 0.001 / t_stream, 1),
                "move_wall_s": round(t_done, 3),
                "dropped_cycles": plc.dropped_cycles,
            }


def _percentiles(x: list[float]) -> dict[str, float]:
    a = np.array(x) * 1e3
    return {
        "p50_ms": round(float(np.percentile(a, 50)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
    }


def _round_trip(robot: cr.Robot, n: int) -> dict[str, object]:
    with SimulatedPlc(robot) as plc:
        with AdsController.connect(robot, **plc.address, mode="pose") as ctrl:

            def halt(c: CableRefCommand) -> None:
                c.command = Command.HALT

            cmd, read = [], []
            for _ in range(n):
                t = time.perf_counter()
                ctrl._send(halt, "bench HALT")  # noqa: SLF001 - status read + write + ack
                cmd.append(time.perf_counter() - t)
            for _ in range(n):
                t = time.perf_counter()
                ctrl.status()
                read.append(time.perf_counter() - t)
            return {
                "command_round_trip": {"n": n, **_percentiles(cmd)},
                "status_read": {"n": n, **_percentiles(read)},
            }


def main() -> None:
    quick = "--quick" in sys.argv
    robot = cr.Robot.from_toml(ROBOT)
    out: dict[str, object] = {
        "what": "ADS over loopback, pyads 3.6.0 test server, simulated PLC at 1 ms",
        "robot": robot.name,
        "n_cables": robot.n_cables,
        "samples_per_chunk": samples_per_chunk(robot.n_cables),
        "chunk_bytes": ctypes.sizeof(CableRefCommand),
    }
    out["stream_burst_real_time_plc"] = _stream(robot, 1.0, 2.0)
    out["stream_sustained_plc_at_20x"] = _stream(robot, 20.0, 5.0 if quick else 20.0)
    out.update(_round_trip(robot, 200 if quick else 1000))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
