"""Per-frame cost of the pose sensor on 1280 x 720 JPEG frames, next to plain OpenCV.

Both sides do the same steps in the same process: JPEG decode, findChessboardCorners (same
flags), cornerSubPix (same window), solvePnP ITERATIVE. cableref adds its checks, the board-frame
resolution from the square colours and the covariance from the PnP Jacobian. Prints one JSON
object with medians in ms. ``tracked_region_decode``: tracking with the frame decoded only
around the board (``_core.decode_gray_region``, what ``MjpegSource`` does on the tracker's hint).

    PYTHONPATH=python python benches/bench_pose.py [--frames 60]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import cv2
import numpy as np

from cableref import _core
from cableref.camera import Frame
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor
from cableref.vision.pattern import CLASSIC_FLAGS, SUBPIX_CRITERIA, auto_subpix_window


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    cam = Camera(
        camera_matrix=[[1000.0, 0, 639.5], [0, 1000.0, 359.5], [0, 0, 1]],
        dist_coeffs=[-0.1, 0.05, 0, 0, 0],
        image_size=(1280, 720),
    )
    pat = Pattern.parse("chessboard:9x6:26.1")
    rng = np.random.default_rng(0)
    centre = np.array([4 * pat.square, 2.5 * pat.square, 0.0])
    jpegs = []
    for i in range(args.frames):
        rv = np.radians([15 + rng.normal(0, 0.2), -10 + rng.normal(0, 0.2), 170])
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rv)[0]
        T[:3, 3] = np.array([0.01 * np.sin(i / 7), 0.0, 0.5]) - T[:3, :3] @ centre
        img = render(pat, cam, T, blur_px=0.8, noise_std=2.0, rng=rng)
        jpegs.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())

    k, d = cam.camera_matrix, cam.dist_coeffs
    obj = pat.object_points
    # the window cableref picks (from the corner spacing), used by both sides
    g0 = cv2.imdecode(np.frombuffer(jpegs[0], np.uint8), cv2.IMREAD_GRAYSCALE)
    _ok, c0 = cv2.findChessboardCorners(g0, (pat.cols, pat.rows), flags=CLASSIC_FLAGS)
    win = auto_subpix_window(c0.reshape(pat.rows, pat.cols, 2))

    def plain(buf: bytes) -> np.ndarray:
        g = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_GRAYSCALE)
        found, c = cv2.findChessboardCorners(g, (pat.cols, pat.rows), flags=CLASSIC_FLAGS)
        c = cv2.cornerSubPix(g, c, (win, win), (-1, -1), SUBPIX_CRITERIA)
        _ok, rvec, tvec = cv2.solvePnP(obj, c, k, d, flags=cv2.SOLVEPNP_ITERATIVE)
        return tvec

    def ours(sensor: PoseSensor, buf: bytes) -> np.ndarray:
        g = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_GRAYSCALE)
        m = sensor.measure(g)
        assert m is not None
        return m.tvec

    def ours_region(sensor: PoseSensor, buf: bytes) -> np.ndarray:
        # what MjpegSource does with the tracker's hint: decode only the board's neighbourhood
        hint = sensor.region_hint()
        if hint is None or not _core.JPEG_REGION_DECODE:
            return ours(sensor, buf)
        band, rect, size = _core.decode_gray_region(buf, hint)
        m = sensor.measure(Frame.from_jpeg_region(band, rect, size, buf, 0, 0.0))
        assert m is not None
        return m.tvec

    def decode_only(buf: bytes) -> object:
        return cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_GRAYSCALE)

    def timed(fn: object) -> float:
        best = []
        for _ in range(args.repeats):
            ts = []
            for buf in jpegs:
                t0 = time.perf_counter()
                fn(buf)  # type: ignore[operator]
                ts.append(time.perf_counter() - t0)
            best.append(statistics.median(ts))
        return min(best) * 1000.0

    sensor = PoseSensor(cam, pat, tracking=False)
    tracking = PoseSensor(cam, pat, roi_tracking=True, tracking=False)
    tracked = PoseSensor(cam, pat)  # the default: corners tracked between frames
    for buf in jpegs[:3]:  # warm up
        plain(buf)
        ours(sensor, buf)
    t_decode = timed(decode_only)
    t_plain = timed(plain)
    t_ours = timed(lambda b: ours(sensor, b))
    t_roi = timed(lambda b: ours(tracking, b))
    t_tracked = timed(lambda b: ours(tracked, b))
    region = PoseSensor(cam, pat)
    t_region = timed(lambda b: ours_region(region, b))
    # accuracy: the tracked poses against a full detection of the same frames
    full, trk = PoseSensor(cam, pat, tracking=False), PoseSensor(cam, pat)
    d_mm, d_deg = [], []
    for buf in jpegs:
        g = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_GRAYSCALE)
        a, b = full.measure(g), trk.measure(g)
        assert a is not None and b is not None
        d_mm.append(1000.0 * float(np.linalg.norm(a.T_cw[:3, 3] - b.T_cw[:3, 3])))
        r = a.T_cw[:3, :3].T @ b.T_cw[:3, :3]
        d_deg.append(float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))))
    out = {
        "frame": "1280x720 JPEG q90, chessboard 9x6 at 0.5 m",
        "frames": args.frames,
        "subpix_window": win,
        "decode_ms": round(t_decode, 3),
        "plain_opencv_ms": round(t_plain, 3),
        "cableref_ms": round(t_ours, 3),
        "ratio": round(t_ours / t_plain, 3),
        "cableref_roi_tracking_ms": round(t_roi, 3),
        "roi_ratio": round(t_roi / t_plain, 3),
        "cableref_tracked_ms": round(t_tracked, 3),
        "tracked_ratio": round(t_tracked / t_plain, 3),
        "tracked_frames": f"{trk.tracked_frames}/{args.frames}",
        "cableref_tracked_region_decode_ms": round(t_region, 3),
        "tracked_region_decode_ratio": round(t_region / t_plain, 3),
        "region_decode": _core.JPEG_REGION_DECODE,
        "tracked_vs_full_max_mm": round(max(d_mm), 5),
        "tracked_vs_full_max_deg": round(max(d_deg), 5),
        "opencv": cv2.__version__,
        "threads": cv2.getNumThreads(),
        "machine": platform.machine(),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
