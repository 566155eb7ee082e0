"""Frames per second through the measurement pipeline: a loopback MJPEG camera at a given rate,
``MjpegSource`` (HTTP, multipart parsing, decode in its reader thread, newest frame kept) and
``measure_window`` with the pose sensor: tracking with region decodes (the reader decodes only
the tracked board's neighbourhood, ``MjpegSource.set_region_hint``), tracking with whole frames,
and full detections, for comparison. ``cpu_ms_per_frame`` is this process's CPU time (reader
thread and measurement loop) per frame received.

Prints one JSON object. ``python benches/bench_pipeline.py [--fps 120] [--window-s 3]``.
The camera runs in a child process (``MjpegServer`` serving pre-encoded 1280 x 720 JPEGs of a
rendered chessboard, each stamped with its capture time), so that it does not share this
process's GIL; on this 2-core machine it still shares the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

SERVER = r"""
import sys, time
import cv2, numpy as np
from cableref.camera.server import MjpegServer
from cableref.sim.render import render
from cableref.vision import Camera, Pattern
fps = float(sys.argv[1])
cam = Camera(camera_matrix=[[1000.0, 0, 639.5], [0, 1000.0, 359.5], [0, 0, 1]],
             dist_coeffs=[-0.1, 0.05, 0, 0, 0], image_size=(1280, 720))
pat = Pattern.parse("chessboard:9x6:26.1")
rng = np.random.default_rng(0)
centre = np.array([4 * pat.square, 2.5 * pat.square, 0.0])
jpegs = []
for i in range(16):
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.radians([15.0, -10.0, 170.0]))[0]
    T[:3, 3] = np.array([0.0005 * np.sin(i / 3), 0.0, 0.5]) - T[:3, :3] @ centre
    img = render(pat, cam, T, blur_px=0.8, noise_std=2.0, rng=rng)
    jpegs.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
with MjpegServer(lambda seq: jpegs[seq % len(jpegs)], fps=fps) as srv:
    print(srv.url, flush=True)
    sys.stdin.read()
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--fps", type=float, default=120.0, help="the camera's frame rate")
    ap.add_argument("--window-s", type=float, default=3.0, help="length of each window (s)")
    args = ap.parse_args()

    from cableref.base.clock import RealClock
    from cableref.camera.mjpeg import MjpegSource
    from cableref.procedure.measure import measure_window
    from cableref.vision import Camera, PoseSensor

    cam = Camera(
        camera_matrix=[[1000.0, 0, 639.5], [0, 1000.0, 359.5], [0, 0, 1]],
        dist_coeffs=[-0.1, 0.05, 0, 0, 0],
        image_size=(1280, 720),
    )
    server = subprocess.Popen(
        [sys.executable, "-c", SERVER, str(args.fps)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert server.stdout is not None
    url = server.stdout.readline().strip()
    results = {}
    try:
        for name, tracking, region in (
            ("tracking", True, True),
            ("tracking_whole_frames", True, False),
            ("full_detection", False, False),
        ):
            with MjpegSource(url, region_decode=region) as source:
                source.latest(10.0)
                time.sleep(1.0)  # the stream at its rate
                sensor = PoseSensor(cam, "chessboard:9x6:26.1", tracking=tracking)
                before = source.stats()
                cpu0 = time.process_time()
                t0 = time.perf_counter()
                m = measure_window(
                    source,
                    sensor,
                    RealClock(),
                    window_s=args.window_s,
                    mounting="camera_fixed",
                    max_reprojection_px=2.0,
                )
                wall = time.perf_counter() - t0
                cpu = time.process_time() - cpu0
                after = source.stats()
                received = after["frames"] - before["frames"]
                window = args.window_s  # frames are taken until the window's end
                results[name] = {
                    "frames_measured": m.estimate.n_total,
                    "frames_kept": m.estimate.n_frames,
                    # frames per second of the window
                    "measured_fps": m.estimate.n_total / window,
                    "tracked_frames": sensor.tracked_frames,
                    "received_fps": received / wall,
                    "region_frames": after["region_frames"] - before["region_frames"],
                    "cpu_ms_per_frame": 1e3 * cpu / max(1, received),
                    # after the window: filtering and averaging its frames
                    "aggregate_s": wall - window,
                }
    finally:
        assert server.stdin is not None
        server.stdin.close()
        server.wait(10)
    print(
        json.dumps(
            {
                "machine": platform.machine(),
                "cores": os.cpu_count(),
                "camera": f"1280x720 MJPEG q90 at {args.fps:g} fps on loopback (child process)",
                "window_s": args.window_s,
                **results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
