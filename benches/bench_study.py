"""How fast ``cableref study`` runs cases: the figures quoted in the README ("Studies").

1. cases per core-minute with the rendered and with the surrogate sensor (1 worker);
2. a study of ``--cases`` surrogate cases on 2 local workers against 1 (the speed-up);
3. the same cases on a Dask LocalCluster of 2 workers (loopback) against the local pool;
4. the scheduler's overhead per case: the wall time of the workers not spent in a case
   (``workers x wall - sum of the rows' wall_s``) over the cases.

    python benches/bench_study.py [--cases 200] [--rendered 6] [--json]

Every study runs in a fresh temporary folder (nothing resumed). On a machine shared with other
work the speed-ups are what was left to this one, not what two idle cores give.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from cableref.app.study.runner import run_study
from cableref.app.study.spec import parse_spec


def spec(cases: int, sensor: str) -> Any:
    """``cases`` homing cases (two strategies, the default drift, seeds for the rest)."""
    return parse_spec(
        {
            "cell": "homing",
            "seeds": max(1, cases // 2),
            "sensor": sensor,
            "axes": {"strategy": ["paper", "jacobian"]},
        },
        Path.cwd(),
    )


def timed(sensor: str, cases: int, *, workers: int = 1, client: Any = None) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        s = spec(cases, sensor)
        t0 = time.perf_counter()
        run_study(s, Path(tmp) / "out", workers=workers, client=client)
        wall = time.perf_counter() - t0
        rows = pq.read_table(Path(tmp) / "out").to_pylist()
    n = len(rows)
    busy = sum(r["wall_s"] for r in rows)
    return {
        "sensor": sensor,
        "cases": n,
        "workers": workers,
        "wall_s": wall,
        "cases_per_core_min": 60.0 * n / (wall * workers),
        "case_s_median": sorted(r["wall_s"] for r in rows)[n // 2],
        "overhead_ms_per_case": 1000.0 * (wall * workers - busy) / n,
        "converged": sum(bool(r["converged"]) for r in rows),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200, help="surrogate cases of the scaling runs")
    ap.add_argument("--rendered", type=int, default=6, help="rendered cases (cost per case)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    out: dict[str, Any] = {"cpus": os.cpu_count(), "load_avg": os.getloadavg()}
    out["rendered_1"] = timed("rendered", a.rendered)
    out["surrogate_1"] = timed("surrogate", a.cases)
    out["surrogate_2"] = timed("surrogate", a.cases, workers=2)
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        out["dask_2"] = timed("surrogate", a.cases, workers=2, client=client)
    out["load_avg_after"] = os.getloadavg()
    out["speedup_2_over_1"] = out["surrogate_1"]["wall_s"] / out["surrogate_2"]["wall_s"]
    out["dask_over_local"] = out["dask_2"]["wall_s"] / out["surrogate_2"]["wall_s"]
    out["surrogate_over_rendered"] = (
        out["surrogate_1"]["cases_per_core_min"] / out["rendered_1"]["cases_per_core_min"]
    )
    if a.json:
        print(json.dumps(out, indent=1))
        return
    for k in ("rendered_1", "surrogate_1", "surrogate_2", "dask_2"):
        r = out[k]
        print(
            f"{k:12s} {r['cases']:4d} cases  {r['wall_s']:7.1f} s  "
            f"{r['cases_per_core_min']:6.1f} cases/core-min  median case {r['case_s_median']:.2f} s"
            f"  overhead {r['overhead_ms_per_case']:6.1f} ms/case  converged {r['converged']}"
        )
    print(
        f"2 workers over 1: {out['speedup_2_over_1']:.2f}x; LocalCluster / local pool: "
        f"{out['dask_over_local']:.2f}; surrogate / rendered: {out['surrogate_over_rendered']:.0f}x"
    )
    print(f"load average before {out['load_avg']}, after {out['load_avg_after']}")


if __name__ == "__main__":
    main()
