"""A refactoring's safety net: a fixed set of deterministic demo runs, printed to the last digit.

``python benches/bench_regression.py [--jobs 2] [--out FILE]`` runs each case through the real
command (``cableref demo ... --json``, virtual clock, fixed seed) and prints one JSON object and a
table: status, iterations and the final errors against the simulator's ground truth. Runs on the
virtual clock are deterministic (docs/DESIGN.md), so two versions of the code that behave alike
print the same table; ``--compare FILE`` (a previous ``--out``) says which cases differ.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from typing import Any

#: name, the demo's arguments
CASES: list[tuple[str, list[str]]] = [
    ("homing paper s0", ["homing", "--seed", "0", "--strategy", "paper"]),
    ("homing jacobian s1", ["homing", "--seed", "1", "--strategy", "jacobian"]),
    ("facade geodesic s2", ["facade", "--seed", "2", "--strategy", "geodesic"]),
    ("homing paper quick s3", ["homing", "--seed", "3", "--strategy", "paper", "--quick-measure"]),
    (
        "homing jacobian rog30 s4",
        ["homing", "--seed", "4", "--strategy", "jacobian", "--rog-error-deg", "30,0,0"],
    ),
    (
        "facade scene paper s5",
        ["facade", "--seed", "5", "--strategy", "paper", "--pattern", "scene"],
    ),
]


def one(case: tuple[str, list[str]]) -> dict[str, Any]:
    name, args = case
    with tempfile.TemporaryDirectory() as d:
        p = subprocess.run(
            [sys.executable, "-m", "cableref", "demo", *args, "--out", d, "--json"],
            capture_output=True,
            text=True,
            timeout=600,
        )
    if p.stdout.strip() == "":
        return {"case": name, "status": f"exit {p.returncode}: {p.stderr.strip()[-300:]}"}
    s = json.loads(p.stdout)
    return {
        "case": name,
        "status": s["status"],
        "iterations": s["iterations"],
        "position_mm": s["error_after"]["position_mm"],
        "orientation_deg": s["error_after"]["orientation_deg"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--out", default=None, help="write the JSON here too")
    ap.add_argument("--compare", default=None, help="a previous --out to compare with")
    a = ap.parse_args()
    with ThreadPoolExecutor(a.jobs) as ex:
        runs = list(ex.map(one, CASES))
    text = json.dumps(runs, indent=2)
    print(text)
    if a.out:
        with open(a.out, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    print("\n| case | status | iterations | position after [mm] | orientation after [deg] |")
    print("|---|---|---|---|---|")
    for r in runs:
        pos = " ".join(f"{v:+.9f}" for v in r.get("position_mm", []))
        ang = " ".join(f"{v:+.9f}" for v in r.get("orientation_deg", []))
        print(f"| {r['case']} | {r['status']} | {r.get('iterations', '')} | {pos} | {ang} |")
    if a.compare:
        with open(a.compare, encoding="utf-8") as f:
            before = {r["case"]: r for r in json.load(f)}
        differ = [r["case"] for r in runs if before.get(r["case"]) != r]
        print(
            f"\n{len(runs) - len(differ)} of {len(runs)} cases as before"
            + (f"; differ: {', '.join(differ)}" if differ else "")
        )
        if differ:
            sys.exit(1)


if __name__ == "__main__":
    main()
