"""MJPEG decode throughput at 1280 x 720: JPEG decode, multipart parsing, and the whole reader.

- ``decode_bgr_fps`` / ``decode_gray_fps``: ``cv2.imdecode`` of one 1280 x 720 JPEG (BGR, as
  ``MjpegSource`` does, and grayscale for comparison), frames per second on one core;
- ``parser_mb_per_s``: ``MultipartParser`` on a stream of such parts fed in 64 KB chunks;
- ``loopback_fps``: frames per second that ``MjpegSource`` receives, parses and decodes from an
  ``MjpegServer`` on 127.0.0.1 that sends as fast as it can (the reader's ceiling).

Prints one JSON object.

    PYTHONPATH=python python benches/bench_decode.py [--seconds 2] [--quality 90]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import cv2
import numpy as np

from cableref.camera import MjpegServer, MjpegSource, MultipartParser, decode_image

W, H = 1280, 720


def test_image(seed: int = 0) -> np.ndarray:
    """A camera-like 1280 x 720 BGR image: a chessboard, gradients, texture and sensor noise."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W]
    board = (((x // 60) + (y // 60)) % 2 * 160 + 40).astype(np.float32)
    shade = 40.0 * np.sin(x / 97.0) * np.cos(y / 53.0)
    gray = board + shade + rng.normal(0.0, 6.0, (H, W))
    img = np.clip(np.stack([gray * 0.9, gray, gray * 1.05], axis=2), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(cv2.GaussianBlur(img, (3, 3), 0.8))


def rate(fn: object, seconds: float, repeats: int = 3) -> float:
    """Median calls per second of ``fn()`` over ``repeats`` runs of about ``seconds`` / repeats."""
    assert callable(fn)
    results = []
    for _ in range(repeats):
        n = 0
        t0 = time.perf_counter()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= seconds / repeats:
                break
        results.append(n / dt)
    return statistics.median(results)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--quality", type=int, default=90)
    args = ap.parse_args()
    cv2.setNumThreads(1)

    img = test_image()
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, args.quality])
    assert ok
    jpeg = buf.tobytes()
    arr = np.frombuffer(jpeg, np.uint8)

    decode_bgr = rate(lambda: decode_image(jpeg), args.seconds)
    decode_gray = rate(lambda: cv2.imdecode(arr, cv2.IMREAD_GRAYSCALE), args.seconds)

    part = (
        b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
        + str(len(jpeg)).encode()
        + b"\r\n\r\n"
        + jpeg
        + b"\r\n"
    )
    stream = part * 50
    chunks = [stream[i : i + 65536] for i in range(0, len(stream), 65536)]

    def parse() -> None:
        p = MultipartParser("frame", 8_000_000)
        for c in chunks:
            p.feed(c)

    parser_rate = rate(parse, args.seconds)
    parser_mb_s = parser_rate * len(stream) / 1e6

    with MjpegServer(lambda seq: jpeg, fps=1000.0) as srv:
        with MjpegSource(srv.url, timeout=5.0) as cam:
            cam.latest(timeout=5.0)
            time.sleep(0.2)
            f0 = cam.stats()["frames"]
            t0 = time.monotonic()
            time.sleep(args.seconds)
            loopback = (cam.stats()["frames"] - f0) / (time.monotonic() - t0)

    print(
        json.dumps(
            {
                "bench": "camera_decode",
                "width": W,
                "height": H,
                "jpeg_quality": args.quality,
                "jpeg_bytes": len(jpeg),
                "decode_bgr_fps": round(decode_bgr, 1),
                "decode_bgr_ms": round(1000.0 / decode_bgr, 3),
                "decode_gray_fps": round(decode_gray, 1),
                "parser_mb_per_s": round(parser_mb_s, 1),
                "parser_parts_per_s": round(parser_rate * 50, 1),
                "loopback_fps": round(loopback, 1),
                "opencv": cv2.__version__,
                "python": platform.python_version(),
                "cpus": os.cpu_count(),
            }
        )
    )


if __name__ == "__main__":
    main()
