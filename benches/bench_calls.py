"""The cost of a call from Python: one-pose IK, the cycle sampler, and a whole 2 s move.

Prints one JSON object. ``python benches/bench_calls.py [--repeat N]``.

- ``ik``: ``Robot.ik(pose)`` for one pose (a float64 array, and a list), per call, against the
  Rust work alone (the batch path's cost per pose).
- ``move``: a 2 s septic move of IPAnema 3 sampled at 1 ms, counted from the constructor:
  ``Trajectory(...)`` then ``.sample(0.001)`` (which checks every sample against the limits),
  against vectorised NumPy of the same math (``benches/bench_sampler.py``'s ``numpy_move``),
  in three conditions: as the machine is, with a busy loop on another core, and with the core's
  thread pool limited to one thread (``RAYON_NUM_THREADS=1``, in a child process).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import cableref as cr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sampler import DT, DURATION, END, START, median_time, numpy_move  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def per_call_us(fn, n: int = 200_000) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def move_figures(robot: cr.Robot, repeat: int) -> dict[str, float]:
    def ours() -> None:
        cr.Trajectory(robot, START, END, duration=DURATION).sample(DT)

    t = cr.Trajectory(robot, START, END, duration=DURATION).sample(DT).t
    mine = median_time(ours, repeat)  # cableref first (see bench_sampler: BLAS threads spin)
    numpy_t = median_time(lambda: numpy_move(robot, t), repeat)
    return {
        "cableref_ms": mine * 1e3,
        "numpy_ms": numpy_t * 1e3,
        "ratio_numpy_over_cableref": numpy_t / mine,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--move-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    robot = cr.Robot.from_toml(ROOT / "examples" / "robots" / "ipanema3.toml")
    if args.move_only:  # the single-threaded child
        print(json.dumps(move_figures(robot, args.repeat)))
        return

    pose = np.array([0.1, -0.2, 1.0, 0.01, -0.02, 0.05])
    as_list = pose.tolist()
    poses = np.tile(pose, (2001, 1))
    batch = median_time(lambda: robot.ik(poses), args.repeat)
    out = np.zeros(robot.n_cables)
    traj = cr.Trajectory(robot, START, END, duration=DURATION)
    n = len(traj.sample(DT).t)
    next_into = []
    for _ in range(20):
        sp = traj.sampler(DT)
        t0 = time.perf_counter()
        while sp.next_into(out) is not None:
            pass
        next_into.append((time.perf_counter() - t0) / n)

    idle = move_figures(robot, args.repeat)
    busy_proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.2)
        busy = move_figures(robot, args.repeat)
    finally:
        busy_proc.kill()
        busy_proc.wait()
    child = subprocess.run(
        [sys.executable, __file__, "--move-only", "--repeat", str(args.repeat)],
        env={**os.environ, "RAYON_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        check=True,
    )
    single = json.loads(child.stdout)

    print(
        json.dumps(
            {
                "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
                "cores": os.cpu_count(),
                "python": platform.python_version(),
                "ik": {
                    "robot_ik_array_us": per_call_us(lambda: robot.ik(pose)),
                    "robot_ik_list_us": per_call_us(lambda: robot.ik(as_list), 50_000),
                    "rust_work_per_pose_us": batch / len(poses) * 1e6,
                },
                "sampler_next_into_us": statistics.median(next_into) * 1e6,
                "move_2s_at_1ms_from_constructor": {
                    "samples": n,
                    "as_is": idle,
                    "other_core_busy": busy,
                    "single_thread": single,
                },
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
