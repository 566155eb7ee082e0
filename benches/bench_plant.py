"""The physical plant's cost and what the procedure does against it (docs/DESIGN.md, "The physical
plant").

``python benches/bench_plant.py`` prints the time of one true-pose solve (elastic and catenary,
warm-started along a move, as the simulated controller does it) and a simulated homing run's
CPU time on each plant against the rigid one (same seed, virtual clock; CPU, not wall, since the
machine is shared).

``python benches/bench_plant.py --table --seeds 20 [--jobs 2]`` runs homing and facade with each
plant, the friction band off and on (0.2 mm), and the band with the final approach from one side,
over the seeds, and prints the README's table: converged share, median and largest iteration
count, the final errors (median and 95th percentile of the largest position component and of the
largest angle), and the share within 0.1 mm / 0.01 deg in at most 8 iterations.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robots" / "ipanema3.toml"
CELLS = {
    "homing": ROOT / "examples" / "cells" / "homing.toml",
    "facade": ROOT / "examples" / "cells" / "facade.toml",
}

#: name, [sim] lines, [procedure] lines
VARIANTS: list[tuple[str, str, str]] = [
    ("rigid", "", ""),
    ("elastic", 'plant = "elastic"\n', ""),
    ("catenary", 'plant = "catenary"\n', ""),
    ("catenary, band 0.2 mm", 'plant = "catenary"\nhysteresis_mm = 0.2\n', ""),
    (
        "catenary, band 0.2 mm, approach 4 mm",
        'plant = "catenary"\nhysteresis_mm = 0.2\n',
        "approach_mm = 4.0\n",
    ),
]


def cell_file(scenario: str, sim_lines: str, proc_lines: str, directory: Path) -> Path:
    text = CELLS[scenario].read_text()
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{ROBOT.as_posix()}"')
    text = text.replace("[sim]\n", "[sim]\n" + sim_lines, 1)
    text = text.replace("[procedure]\n", "[procedure]\n" + proc_lines, 1)
    p = directory / f"{scenario}-{abs(hash((sim_lines, proc_lines)))}.toml"
    p.write_text(text)
    return p


def run_one(args: tuple[str, str, str, str, int, str]) -> dict[str, Any]:
    scenario, name, sim_lines, proc_lines, seed, camera = args
    from cableref.app.demo import DemoOptions, run_demo

    with tempfile.TemporaryDirectory() as d:
        cell = cell_file(scenario, sim_lines, proc_lines, Path(d))
        t0, c0 = time.perf_counter(), time.process_time()
        s = run_demo(
            DemoOptions(
                scenario, cell_file=cell, seed=seed, out=Path(d) / "run", camera_preset=camera
            )
        )
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    err = s.get("error_after") or {}
    return {
        "scenario": scenario,
        "variant": name,
        "camera": camera,
        "seed": seed,
        "status": s["status"],
        "iterations": s["iterations"],
        "position_mm": max(abs(v) for v in err.get("position_mm", [float("nan")])),
        "orientation_deg": max(abs(v) for v in err.get("orientation_deg", [float("nan")])),
        "wall_s": wall,
        "cpu_s": cpu,
    }


def solve_times() -> None:
    from cableref.base.clock import VirtualClock
    from cableref.robot import Robot
    from cableref.robot.trajectory import Trajectory
    from cableref.sim.config import SimConfig
    from cableref.sim.plant import PhysicalPlant

    robot = Robot.from_toml(ROBOT)
    home = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    end = np.array([0.3, -0.2, 1.2, 0.02, 0.0, 0.05])
    lengths = Trajectory(robot, home, end, duration=2.0).sample(0.001).lengths
    for kind in ("elastic", "catenary"):
        p = PhysicalPlant(robot, np.zeros(8), home, SimConfig(plant=kind), VirtualClock())
        p.command_lengths(lengths[0])
        times = []
        for k in range(1, len(lengths), 2):  # every 2 ms along the move, warm-started
            t0 = time.perf_counter()
            p.command_lengths(lengths[k])
            times.append(time.perf_counter() - t0)
        cold = []
        for _ in range(50):  # from the commanded pose, 2-3 cm off the rest pose
            t0 = time.perf_counter()
            p.solve(lengths[-1], guess=end)
            cold.append(time.perf_counter() - t0)
        t = np.array(times) * 1e3
        print(
            f"{kind:9s} solve: median {np.median(t):.3f} ms, p99 {np.percentile(t, 99):.3f} ms "
            f"warm ({len(t)} along a 2 s move); median {np.median(cold) * 1e3:.3f} ms from the "
            f"commanded pose"
        )


def run_costs(seed: int) -> None:
    rows = []
    for name, sim_lines, _ in VARIANTS[:3]:
        r = run_one(("homing", name, sim_lines, "", seed, "default"))
        rows.append(r)
    base = rows[0]["cpu_s"]
    for r in rows:
        print(
            f"homing seed {seed} {r['variant']:9s}: {r['cpu_s']:.1f} s CPU "
            f"({r['cpu_s'] / base:.2f}x rigid; {r['wall_s']:.1f} s wall), "
            f"{r['status']} in {r['iterations']} iterations"
        )


def table(
    seeds: int,
    jobs: int,
    cameras: list[str],
    out: str | None,
    scenarios: list[str],
    variants: list[tuple[str, str, str]],
) -> None:
    cases = [
        (sc, name, sl, pl, seed, cam)
        for cam in cameras
        for sc in scenarios
        for name, sl, pl in variants
        for seed in range(seeds)
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(jobs) as ex:
        runs = list(ex.map(run_one, cases))
    if out:
        Path(out).write_text(json.dumps(runs, indent=1) + "\n")
    print(f"{len(runs)} runs in {time.perf_counter() - t0:.0f} s\n")
    print(
        "| camera | scenario | plant | converged | iterations median / max | position mm "
        "median / p95 | angle deg median / p95 | within 0.1 mm, 0.01 deg, <= 8 it. |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for cam in cameras:
        for sc in scenarios:
            for name, _, _ in variants:
                rs = [
                    r for r in runs if (r["camera"], r["scenario"], r["variant"]) == (cam, sc, name)
                ]
                conv = sum(r["status"] == "converged" for r in rs)
                it = np.array([r["iterations"] for r in rs])
                pos = np.array([r["position_mm"] for r in rs])
                ang = np.array([r["orientation_deg"] for r in rs])
                ok = sum(
                    r["position_mm"] < 0.1 and r["orientation_deg"] < 0.01 and r["iterations"] <= 8
                    for r in rs
                )
                n = len(rs)
                print(
                    f"| {cam} | {sc} | {name} | {conv}/{n} | {np.median(it):.0f} / {it.max()} "
                    f"| {np.nanmedian(pos):.3f} / {np.nanpercentile(pos, 95):.3f} "
                    f"| {np.nanmedian(ang):.4f} / {np.nanpercentile(ang, 95):.4f} | {ok}/{n} |"
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--table", action="store_true", help="the seeds' table instead of the costs")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--cameras", default="default", help="comma-separated: default,paper")
    ap.add_argument("--seed", type=int, default=0, help="the cost run's seed")
    ap.add_argument("--out", default=None, help="with --table: every run as JSON here")
    ap.add_argument("--scenarios", default="homing,facade", help="comma-separated")
    ap.add_argument(
        "--variants", default="0,1,2,3,4", help="comma-separated indices of VARIANTS (0: rigid)"
    )
    a = ap.parse_args()
    if a.table:
        variants = [VARIANTS[int(i)] for i in a.variants.split(",")]
        table(a.seeds, a.jobs, a.cameras.split(","), a.out, a.scenarios.split(","), variants)
    else:
        solve_times()
        run_costs(a.seed)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
