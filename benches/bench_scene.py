"""The scene sensor (``pattern = "scene"``) at 1280 x 720: frames per second and its parts,
per feature type, on the simulated facade cell's view of its textured plane.

Frames are the simulated camera's (render, blur, noise, JPEG at the cell's quality), decoded to
grey once, so the figures are the sensor's alone (decoding: ``benches/bench_decode.py``). For
each feature type (ORB, SIFT; AKAZE is not in OpenCV 5's main modules):

- ``full``: every frame from scratch: features, ratio-tested matches, USAC_MAGSAC homography,
  decomposition, Lucas-Kanade refinement and the pose fit (what a frame costs after a move);
- ``tracked``: the frames of a measurement window, tracked from the last pose (LK and the fit
  only; a frame that fails the checks falls back to ``full``);
- the parts of ``full``: detect+describe, match, homography, refine;
- ``plain``: plain OpenCV on the same frames in the same run, timed alternately with each
  (the same load on both), what a tutorial does: ORB (1500
  features), Lowe's ratio 0.8 against the reference's descriptors, ``findHomography`` with
  USAC_MAGSAC at 2.5 px in pixels (a homography, no pose); the ratios ``full / plain`` and
  ``tracked / plain`` put the figures beside it on a machine whose load varies.

    python benches/bench_scene.py [--frames 40] [--features orb,sift]

Prints a table on stderr and one JSON object on stdout. The per-frame repeatability next to the
chessboard's: ``python benches/bench_repeatability.py --patterns chessboard,scene``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from typing import Any

import cv2
import numpy as np

from cableref.app.cell import default_cell, load_cell
from cableref.base.clock import VirtualClock
from cableref.sim.cell import SimCell
from cableref.vision import Pattern, SceneSensor
from cableref.vision.features import detect_features
from cableref.vision.scene import build_reference


def _timed(f: Any, g: np.ndarray) -> tuple[float, float]:
    """Wall and CPU (process) time of ``f(g)``, ms."""
    w0, c0 = time.perf_counter(), time.process_time()
    f(g)
    return (time.perf_counter() - w0) * 1000.0, (time.process_time() - c0) * 1000.0


def _median_ms(f: Any, frames: list[np.ndarray]) -> float:
    return statistics.median(_timed(f, g)[0] for g in frames)


def _beside(f: Any, plain: Any, frames: list[np.ndarray]) -> dict[str, float]:
    """``f`` and plain OpenCV frame by frame, alternately (the same load on both): the medians
    of their wall and CPU times (ms) and the ratios."""
    t = np.array([[*_timed(f, g), *_timed(plain, g)] for g in frames])
    wall, cpu, pw, pc = np.median(t, axis=0)
    return {
        "wall_ms": float(wall),
        "cpu_ms": float(cpu),
        "plain_wall_ms": float(pw),
        "plain_cpu_ms": float(pc),
        "over_plain_wall": float(wall / pw),
        "over_plain_cpu": float(cpu / pc),
    }


def _plain_opencv(reference: np.ndarray) -> Any:
    """Plain OpenCV's ORB + ratio + USAC_MAGSAC (pixels) of a frame against ``reference``."""
    orb = cv2.ORB_create(nfeatures=1500)  # type: ignore[attr-defined]
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    k1, d1 = orb.detectAndCompute(reference, None)
    p1 = np.float64([k.pt for k in k1])

    def plain(g: np.ndarray) -> None:
        k2, d2 = orb.detectAndCompute(g, None)
        good = [m for m in bf.knnMatch(d1, d2, k=2) if len(m) == 2]
        good = [m[0] for m in good if m[0].distance < 0.8 * m[1].distance]
        a = p1[[m.queryIdx for m in good]]
        b = np.float64([k2[m.trainIdx].pt for m in good])
        H, _ = cv2.findHomography(a, b, cv2.USAC_MAGSAC, 2.5, maxIters=2000, confidence=0.999)
        if H is None:
            raise SystemExit("plain OpenCV: no homography")

    return plain


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--features", default="orb,sift")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV's threads (CPU time: one)")
    a = ap.parse_args()
    cv2.setNumThreads(a.threads)
    cfg = load_cell(default_cell("facade")).with_overrides(pattern=Pattern.parse("scene"))
    clock = VirtualClock()
    cell = SimCell(cfg, clock)
    cell.place_true(np.r_[cfg.sim.target_position_m, np.radians(cfg.sim.target_orientation_deg)])
    clock.sleep(2.0)
    frames = [cell.camera.latest().gray for _ in range(a.frames)]
    mean = np.clip(np.rint(np.mean(np.asarray(frames[:8], np.float32), axis=0)), 0, 255)
    out: dict[str, Any] = {
        "machine": f"{platform.machine()}, {cv2.getNumberOfCPUs()} cores, Python "
        f"{platform.python_version()}, OpenCV {cv2.__version__}",
        "image_size": list(cfg.camera.image_size),
        "frames": a.frames,
        "opencv_threads": a.threads,
        "features": {},
    }
    plain = _plain_opencv(mean.astype(np.uint8))
    for feat in a.features.split(","):
        ref = build_reference(cfg.camera, mean.astype(np.uint8), feat, distance=0.4)  # type: ignore[arg-type]
        sensor = SceneSensor(cfg.camera, f"scene:{feat}", ref)

        def full(g: np.ndarray, s: SceneSensor = sensor, r: Any = ref) -> None:
            s.use(r)  # forget the last pose
            if s.measure(g) is None:
                raise SystemExit(f"{s.features}: lost ({s.last_reason})")

        full_t = _beside(full, plain, frames)
        sensor.use(ref)
        sensor.measure(frames[0])
        track_t = _beside(sensor.measure, plain, frames)
        det = sensor._detector
        t_detect = _median_ms(lambda g, f=feat, d=det: detect_features(g, f, d), frames)
        t_match = _median_ms(sensor.match, frames)
        mt = sensor.match(frames[0])
        assert mt is not None
        m = sensor.measure(frames[0])
        assert m is not None
        out["features"][feat] = {
            "full": full_t,
            "tracked": track_t,
            "full_fps_cpu": 1000.0 / full_t["cpu_ms"],
            "tracked_fps_cpu": 1000.0 / track_t["cpu_ms"],
            "detect_ms": t_detect,
            "detect_match_homography_ms": t_match,
            "reference_keypoints": len(ref.keypoints),
            "matches": mt.n_matches,
            "inliers": mt.n_inliers,
            "tracked_corners": m.n_corners,
            "reprojection_rms_px": m.reprojection_rms_px,
        }
    print(json.dumps(out, indent=2))
    print(
        f"{out['machine']}, {out['image_size'][0]} x {out['image_size'][1]}, OpenCV threads "
        f"{a.threads}; ms per frame, wall (CPU), medians; plain: OpenCV ORB 1500 + ratio + "
        "USAC_MAGSAC in px, timed alternately with each",
        file=sys.stderr,
    )
    print(
        "| features | full: ms (fps by CPU) | full / plain (CPU) | tracked: ms (fps by CPU) "
        "| tracked / plain (CPU) | plain ms | detect ms | detect+match+H ms "
        "| matches / inliers | corners | rms px |",
        file=sys.stderr,
    )
    for feat, d in out["features"].items():
        f, t = d["full"], d["tracked"]
        print(
            f"| {feat} | {f['wall_ms']:.1f} ({f['cpu_ms']:.1f}; {d['full_fps_cpu']:.0f}) | "
            f"{f['over_plain_wall']:.2f} ({f['over_plain_cpu']:.2f}) | {t['wall_ms']:.1f} "
            f"({t['cpu_ms']:.1f}; {d['tracked_fps_cpu']:.0f}) | {t['over_plain_wall']:.2f} "
            f"({t['over_plain_cpu']:.2f}) | {f['plain_wall_ms']:.1f} ({f['plain_cpu_ms']:.1f}) | "
            f"{d['detect_ms']:.1f} | {d['detect_match_homography_ms']:.1f} | "
            f"{d['matches']} / {d['inliers']} | {d['tracked_corners']} | "
            f"{d['reprojection_rms_px']:.3f} |",
            file=sys.stderr,
        )


if __name__ == "__main__":
    main()
