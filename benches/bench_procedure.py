"""Seeds x strategies on the simulated cell: iterations, simulated time, final error.

``python benches/bench_procedure.py [--seeds 20] [--scenario homing] [--quick-measure]
[--rog-error-deg a,b,c] [--camera-preset paper] [--pattern scene] [--occlusion 0.4] [--jobs 2]``
prints one JSON object (per
strategy: mean, std, max) and a table like the README's. Each run is
``cableref.app.demo.run_demo`` with the built-in cell.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

STRATEGIES = ("paper", "geodesic", "jacobian")


Task = tuple[str, str, int, bool, list[float] | None, str | None, str | None, float | None]


def one(args: Task) -> dict[str, Any]:
    from cableref.app.demo import DemoOptions, run_demo

    scenario, strategy, seed, quick, rog, preset, pattern, occlusion = args
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = run_demo(
            DemoOptions(
                scenario,
                seed=seed,
                strategy=strategy,
                out=d,
                quick_measure=quick,
                rog_error_deg=rog,
                camera_preset=preset,
                pattern=pattern,
                occlusion_fraction=occlusion,
            )
        )
        s["wall_s"] = time.perf_counter() - t0
    return s


def stats(v: list[float]) -> dict[str, float]:
    return {
        "mean": statistics.fmean(v),
        "std": statistics.stdev(v) if len(v) > 1 else 0.0,
        "max": max(v),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scenario", default="homing", choices=("homing", "facade"))
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--quick-measure", action="store_true")
    ap.add_argument("--rog-error-deg", default=None, help="a,b,c error of the given R_og")
    ap.add_argument("--camera-preset", default=None, choices=("default", "paper"))
    ap.add_argument("--pattern", default=None, help="pattern spec instead of the cell's (scene)")
    ap.add_argument("--occlusion", type=float, default=None, help="fraction of the board hidden")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    a = ap.parse_args()
    from cableref.reports import eq16_stats

    rog = None if a.rog_error_deg is None else [float(x) for x in a.rog_error_deg.split(",")]
    strategies = a.strategies.split(",")
    tasks: list[Task] = [
        (a.scenario, st, s, a.quick_measure, rog, a.camera_preset, a.pattern, a.occlusion)
        for st in strategies
        for s in range(a.seeds)
    ]
    with ProcessPoolExecutor(a.jobs) as ex:
        runs = list(ex.map(one, tasks))
    out: dict[str, Any] = {
        "scenario": a.scenario,
        "seeds": a.seeds,
        "quick_measure": a.quick_measure,
        "rog_error_deg": rog,
        "camera_preset": a.camera_preset,
        "pattern": a.pattern,
        "occlusion": a.occlusion,
        "strategies": {},
    }
    for st in strategies:
        rs = [r for r in runs if r["strategy"] == st]
        pos = [float(np.linalg.norm(r["error_after"]["position_mm"])) for r in rs]
        ang = [max(abs(v) for v in r["error_after"]["orientation_deg"]) for r in rs]
        out["strategies"][st] = {
            "converged": sum(r["converged"] for r in rs),
            "statuses": sorted({r["status"] for r in rs}),
            "iterations": stats([r["iterations"] for r in rs]),
            "sim_time_s": stats([r["sim_time_s"] for r in rs]),
            "wall_s": stats([r["wall_s"] for r in rs]),
            "position_error_after_mm": stats(pos),
            "largest_angle_after_deg": stats(ang),
            "eq16": eq16_stats(rs),
            "per_seed": [
                {
                    "seed": r["seed"],
                    "status": r["status"],
                    "iterations": r["iterations"],
                    "position_after_max_mm": max(abs(v) for v in r["error_after"]["position_mm"]),
                    "angle_after_max_deg": max(abs(v) for v in r["error_after"]["orientation_deg"]),
                }
                for r in rs
            ],
        }
    by = {st: {r["seed"]: r for r in runs if r["strategy"] == st} for st in strategies}
    if "paper" in by and "jacobian" in by:
        # The target is per seed: jacobian at most half the paper's iterations.
        pairs = [(by["paper"][k], by["jacobian"][k]) for k in by["paper"]]
        out["jacobian_at_most_half_of_paper"] = sum(
            j["converged"] and (not p["converged"] or 2 * j["iterations"] <= p["iterations"])
            for p, j in pairs
        )
    print(json.dumps(out, indent=2))
    print(
        "\n| strategy | converged | iterations (mean ± std, max) | simulated time [s] "
        "| |position| after [mm] (mean / max) | largest angle after [deg] (mean / max) |",
        file=sys.stderr,
    )
    print("|---|---|---|---|---|---|", file=sys.stderr)
    for st, d in out["strategies"].items():
        it, tt = d["iterations"], d["sim_time_s"]
        p, g = d["position_error_after_mm"], d["largest_angle_after_deg"]
        print(
            f"| {st} | {d['converged']}/{a.seeds} | {it['mean']:.1f} ± {it['std']:.1f}, "
            f"{it['max']:.0f} "
            f"| {tt['mean']:.1f} ± {tt['std']:.1f} | {p['mean']:.3f} / {p['max']:.3f} "
            f"| {g['mean']:.4f} / {g['max']:.4f} |",
            file=sys.stderr,
        )
    if "jacobian_at_most_half_of_paper" in out:
        print(
            f"\njacobian converged in at most half the paper's iterations (or where paper did not "
            f"converge) on {out['jacobian_at_most_half_of_paper']} of {a.seeds} seeds",
            file=sys.stderr,
        )


if __name__ == "__main__":
    main()
