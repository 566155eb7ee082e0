"""Where an iteration's time goes, on the simulated homing cell, next to the camera's floor.

Prints one JSON object. ``python benches/bench_iteration_time.py [--seeds N]``.

For the default camera and the paper's (``--camera-preset paper``), with the fixed settle and
with ``--quick-measure``, N seeded homing demos on the virtual clock; from each run's
``summary.json`` (``time_s``), the mean seconds per iteration spent waiting for fresh frames, in
the measurement window, computing, moving and settling. The floor: after a move, a frame that
shows the platform at rest arrives no sooner than the camera's delay, and a window needs
``min_frames`` frames at the camera's rate, so an iteration costs at least
``move + delay_s + min_frames / fps``. On the virtual clock the computation takes no time; run
with ``--real-time`` to see it on the wall clock.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

from cableref.app.cell import default_cell, load_cell
from cableref.app.demo import DemoOptions, run_demo
from cableref.reports import TIME_PHASES


def one_config(preset: str, quick: bool, seeds: int, fast: bool) -> dict[str, Any]:
    cell = load_cell(default_cell("homing"), camera_preset=None if preset == "default" else preset)
    delay_s, fps = float(cell.sim.delay_s), float(cell.sim.fps)
    min_frames = cell.procedure.min_frames
    per_phase: dict[str, list[float]] = {k: [] for k in TIME_PHASES}
    totals, iterations, converged = [], [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(seeds):
            out = Path(tmp) / f"run{seed}"
            s = run_demo(
                DemoOptions(
                    "homing",
                    seed=seed,
                    out=out,
                    fast=fast,
                    quick_measure=quick,
                    camera_preset=None if preset == "default" else preset,
                )
            )
            converged += bool(s["converged"])
            js = json.loads((out / "summary.json").read_text(encoding="utf-8"))
            rows = js["per_iteration"]
            moved = [r for r in rows if r["time_s"]["move_s"] is not None]
            iterations.append(len(moved))
            totals.append(js["time_s"]["elapsed_s"])
            for r in moved:
                for k in TIME_PHASES:
                    per_phase[k].append(float(r["time_s"][k] or 0.0))
    mean = {k: statistics.fmean(v) if v else 0.0 for k, v in per_phase.items()}
    floor = mean["move_s"] + delay_s + min_frames / fps
    return {
        "camera": preset,
        "settle": "quick-measure (capture stamps, early stop)" if quick else "fixed",
        "delay_s": delay_s,
        "fps": fps,
        "converged": f"{converged}/{seeds}",
        "moves_mean": statistics.fmean(iterations),
        "procedure_s_mean": statistics.fmean(totals),
        "per_moved_iteration_s": mean,
        "per_moved_iteration_total_s": sum(mean.values()),
        "floor_per_iteration_s": floor,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--real-time", action="store_true", help="wall clock instead of virtual")
    args = ap.parse_args()
    rows = [
        one_config(preset, quick, args.seeds, not args.real_time)
        for preset in ("default", "paper")
        for quick in (False, True)
    ]
    print(json.dumps({"clock": "wall" if args.real_time else "virtual", "runs": rows}, indent=2))


if __name__ == "__main__":
    main()
