"""Repeatability of the pose sensor under each camera preset, measured, not assumed.

For each preset (``default``: the cell's 1280 x 720 camera; ``paper``: the paper's inexpensive
wireless camera, see ``cableref.sim.camera_presets``) and each distance (400, 500, 600 mm by
default), the homing cell's :class:`~cableref.sim.cell.SimCamera` films the static pattern:
``--frames`` frames are measured one by one by the :class:`~cableref.vision.PoseSensor` (the
per-frame 1-sigma spread, the paper's "repeatability"), then ``--windows`` measurement phases of
the procedure (``measure_window``: 2.5 s of frames, outlier rejection, WMA) give the spread of
what the procedure acts on. Position: the procedure's ``c`` in camera axes (x, y across the
image, z along the optical axis), mm; angles: the Euler angles of ``R_gp``, deg. Prints a table
on stderr and one JSON object on stdout.

    python benches/bench_repeatability.py [--frames 30] [--windows 8] [--distances 400,500,600]
        [--patterns chessboard,scene]

``--patterns``: ``chessboard`` (the cell's 9x6 board) and/or ``scene`` (the textured plane and
the scene sensor, its reference recorded at that distance) or any pattern spec.

The paper (section 4): "in the order of magnitude of 0.1 mm for each position component, and
0.01 to 0.1 deg for each orientation component", at 400 to 600 mm.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import cv2

from cableref.app.repeatability import measure_repeatability
from cableref.sim.camera_presets import CAMERA_PRESETS


def _fmt(v: list[float], digits: int) -> str:
    return " ".join(f"{x:.{digits}f}" for x in v)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30, help="frames per distance (per-frame spread)")
    ap.add_argument("--windows", type=int, default=8, help="measurement windows per distance")
    ap.add_argument("--distances", default="400,500,600", help="camera-pattern distances (mm)")
    ap.add_argument("--presets", default=",".join(CAMERA_PRESETS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--patterns", default="chessboard", help="chessboard, scene or specs")
    args = ap.parse_args()

    distances = [float(v) for v in args.distances.split(",")]
    t0 = time.perf_counter()
    rows = []
    for pattern in args.patterns.split(","):
        spec = None if pattern == "chessboard" else pattern
        for preset in args.presets.split(","):
            for d in distances:
                r = measure_repeatability(
                    preset,
                    d / 1000.0,
                    frames=args.frames,
                    windows=args.windows,
                    seed=args.seed,
                    pattern=spec,
                )
                rows.append({"pattern": pattern, **r})
    print(
        f"{'pattern':10} {'preset':8} {'mm':>5}  {'per frame: x y z (mm)':24} {'a b c (deg)':22} "
        f"{'window: x y z (mm)':24} {'a b c (deg)':22}",
        file=sys.stderr,
    )
    for r in rows:
        w = r.get("window", {"position_mm": [float("nan")] * 3, "angle_deg": [float("nan")] * 3})
        print(
            f"{r['pattern']:10} {r['preset']:8} {r['distance_mm']:5.0f}  "
            f"{_fmt(r['per_frame']['position_mm'], 4):24} "
            f"{_fmt(r['per_frame']['angle_deg'], 4):22} {_fmt(w['position_mm'], 4):24} "
            f"{_fmt(w['angle_deg'], 4):22}",
            file=sys.stderr,
        )
    out = {
        "what": "1-sigma spread of c (mm, camera axes) and of the Euler angles of R_gp (deg)",
        "paper": {"position_mm": 0.1, "angle_deg": [0.01, 0.1], "distance_mm": [400, 600]},
        "frames": args.frames,
        "windows": args.windows,
        "results": rows,
        "wall_s": round(time.perf_counter() - t0, 2),
        "opencv": cv2.__version__,
        "machine": platform.machine(),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
