"""Settle mode still (no capture stamps) against the stamped quick measure, on the simulated cell.

``python benches/bench_still.py [--seeds 20] [--camera-presets default,paper]
[--strategies paper] [--modes stamped,still] [--jobs 2]`` prints one JSON object and a table like
the README's. Per camera preset it first measures the simulated camera's latency as ``cableref
camera latency --cell`` does (into a copy of the built-in homing cell, ``[camera] latency_ms``),
then runs ``cableref.app.demo.run_demo`` homing on that cell for every seed:

- ``stamped``: ``--quick-measure`` (stale frames dropped by their capture stamps);
- ``still``: ``--quick-measure --settle still --no-capture-stamps`` (the camera withholds its
  stamps; frames count from the measured latency after a move, once the pose holds still);
- ``still-unmeasured``: the same on a cell without ``latency_ms`` (the latency assumed is
  ``procedure.settle_s``).

The ratio is the still run's simulated time over the stamped run's, per seed and of the means.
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
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_procedure import stats  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HOMING = ROOT / "examples" / "cells" / "homing.toml"
MODES = ("stamped", "still", "still-unmeasured")

Task = tuple[str, str, int, str, str]


def cell_copy(directory: Path, name: str) -> Path:
    """The built-in homing cell in ``directory``, its robot path made absolute."""
    p = directory / name
    p.write_text(HOMING.read_text().replace('"../robots/', f'"{ROOT}/examples/robots/'))
    return p


def latency(cell: Path, preset: str) -> dict[str, Any]:
    from cableref.app.cell import load_cell
    from cableref.app.latency import cell_latency

    t0 = time.perf_counter()
    out = cell_latency(load_cell(cell, camera_preset=preset), write=True)
    out["wall_s"] = time.perf_counter() - t0
    return out


def one(task: Task) -> dict[str, Any]:
    from cableref.app.demo import DemoOptions, run_demo

    cell, preset, seed, strategy, mode = task
    still = mode != "stamped"
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = run_demo(
            DemoOptions(
                "homing",
                cell_file=cell,
                seed=seed,
                strategy=strategy,
                out=d,
                quick_measure=True,
                camera_preset=preset,
                settle="still" if still else None,
                capture_stamps=False if still else None,
            )
        )
        s["wall_s"] = time.perf_counter() - t0
    s["mode"] = mode
    return s


def summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
    pos = [float(np.linalg.norm(r["error_after"]["position_mm"])) for r in rs]
    ang = [max(abs(v) for v in r["error_after"]["orientation_deg"]) for r in rs]
    return {
        "converged": sum(r["converged"] for r in rs),
        "statuses": sorted({r["status"] for r in rs}),
        "iterations": stats([r["iterations"] for r in rs]),
        "sim_time_s": stats([r["sim_time_s"] for r in rs]),
        "wall_s": stats([r["wall_s"] for r in rs]),
        "position_error_after_mm": stats(pos),
        "largest_angle_after_deg": stats(ang),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--camera-presets", default="default,paper")
    ap.add_argument("--strategies", default="paper")
    ap.add_argument("--modes", default="stamped,still")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    a = ap.parse_args()
    presets = a.camera_presets.split(",")
    strategies = a.strategies.split(",")
    modes = a.modes.split(",")
    for m in modes:
        if m not in MODES:
            ap.error(f"--modes: {m!r} is not one of {', '.join(MODES)}")
    out: dict[str, Any] = {"seeds": a.seeds, "strategies": strategies, "presets": {}}
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(a.jobs) as ex:
        cells: dict[str, dict[str, str]] = {}
        lat: dict[str, Any] = {}
        for preset in presets:
            measured = cell_copy(Path(tmp), f"{preset}-measured.toml")
            lat[preset] = ex.submit(latency, measured, preset)
            cells[preset] = {
                "stamped": str(measured),
                "still": str(measured),
                "still-unmeasured": str(cell_copy(Path(tmp), f"{preset}-unmeasured.toml")),
            }
        latencies = {p: f.result() for p, f in lat.items()}
        tasks: list[Task] = [
            (cells[p][m], p, s, st, m)
            for p in presets
            for st in strategies
            for m in modes
            for s in range(a.seeds)
        ]
        runs = list(ex.map(one, tasks))
    for p in presets:
        lt = latencies[p]
        po: dict[str, Any] = {
            "latency": {k: lt[k] for k in ("latency_ms", "spread_ms", "min_ms", "max_ms")},
            "latency_written": lt["written"]["line"],
            "strategies": {},
        }
        for st in strategies:
            rs = [r for r in runs if r["camera_preset"] == p and r["strategy"] == st]
            by = {m: {r["seed"]: r for r in rs if r["mode"] == m} for m in modes}
            so: dict[str, Any] = {m: summary(list(by[m].values())) for m in modes}
            if "stamped" in by:
                base = by["stamped"]
                for m in modes:
                    if m == "stamped":
                        continue
                    ratios = [by[m][k]["sim_time_s"] / base[k]["sim_time_s"] for k in base]
                    t_base = so["stamped"]["sim_time_s"]["mean"]
                    so[m]["ratio_to_stamped"] = {
                        "of_means": so[m]["sim_time_s"]["mean"] / t_base,
                        "per_seed_median": statistics.median(ratios),
                        "per_seed_max": max(ratios),
                    }
            so["per_seed"] = [
                {
                    "seed": k,
                    **{
                        m: {
                            "status": by[m][k]["status"],
                            "iterations": by[m][k]["iterations"],
                            "sim_time_s": round(by[m][k]["sim_time_s"], 3),
                        }
                        for m in modes
                    },
                }
                for k in sorted(by[modes[0]])
            ]
            po["strategies"][st] = so
        out["presets"][p] = po
    print(json.dumps(out, indent=2))
    print(
        "\n| camera | strategy | mode | converged | iterations (mean ± std, max) "
        "| simulated time [s] | time ratio to stamped (of means; per seed median / max) "
        "| |position| after [mm] (mean / max) | largest angle after [deg] (mean / max) |",
        file=sys.stderr,
    )
    print("|---|---|---|---|---|---|---|---|---|", file=sys.stderr)
    for p, po in out["presets"].items():
        for st, so in po["strategies"].items():
            for m in modes:
                d = so[m]
                it, tt = d["iterations"], d["sim_time_s"]
                ps, g = d["position_error_after_mm"], d["largest_angle_after_deg"]
                r = d.get("ratio_to_stamped")
                ratio = (
                    f"{r['of_means']:.2f}; {r['per_seed_median']:.2f} / {r['per_seed_max']:.2f}"
                    if r
                    else ""
                )
                print(
                    f"| {p} | {st} | {m} | {d['converged']}/{a.seeds} "
                    f"| {it['mean']:.1f} ± {it['std']:.1f}, {it['max']:.0f} "
                    f"| {tt['mean']:.1f} ± {tt['std']:.1f} | {ratio} "
                    f"| {ps['mean']:.3f} / {ps['max']:.3f} | {g['mean']:.4f} / {g['max']:.4f} |",
                    file=sys.stderr,
                )
        lt = po["latency"]
        print(
            f"{p} camera: latency {lt['latency_ms']:.1f} ms, spread {lt['spread_ms']:.1f} ms "
            f"(min {lt['min_ms']:.1f}, max {lt['max_ms']:.1f})",
            file=sys.stderr,
        )


if __name__ == "__main__":
    main()
