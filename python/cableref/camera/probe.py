"""Measure a camera: frame rate, latency estimate, resolution, reconnects (`camera probe`).

Latency cannot be measured from the receiving side alone; the probe reports what it can:

- ``first_frame_s``: from opening the connection to the first complete frame;
- ``latency_s``: median of (arrival time - the camera's ``X-Timestamp``), when the camera stamps its
  parts (mjpg-streamer and :class:`~cableref.camera.server.MjpegServer` do). It is only meaningful
  when both clocks are synchronised (same machine, or NTP/PTP);
- ``interval_ms``: mean, p95 and max of the gaps between frames (jitter; a lossy link shows as long
  gaps).
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Any

import cv2

from cableref.base.errors import CameraError, InputError
from cableref.camera.base import EndOfStream, Frame, FrameSource


def probe(
    source: FrameSource,
    *,
    seconds: float = 5.0,
    snapshot: str | os.PathLike[str] | None = None,
    frame_timeout: float = 5.0,
) -> dict[str, Any]:
    """Read frames from ``source`` for ``seconds`` as fast as they come; return the figures.

    Raises CameraError when no frame at all arrives. ``snapshot`` saves the last frame (its JPEG
    bytes when it has them and the file ends in .jpg/.jpeg, else encoded by OpenCV).
    """
    if not (seconds > 0.0 and seconds <= 3600.0):
        raise InputError(f"--seconds: expected 0 < seconds <= 3600, got {seconds!r}")
    if not (frame_timeout > 0.0 and frame_timeout <= 600.0):
        raise InputError(f"--timeout: expected 0 < timeout <= 600, got {frame_timeout!r}")
    t_open = time.monotonic()
    frames: list[Frame] = []
    latencies: list[float] = []
    errors = 0
    ended = False
    last_error = ""
    first = source.latest(timeout=frame_timeout)
    t_first = time.monotonic()
    frames.append(first)
    deadline = t_first + seconds
    max_frames = int(seconds * 1000) + 10  # bounded even for a source that never waits
    while time.monotonic() < deadline and len(frames) < max_frames:
        try:
            frame = source.latest(
                timeout=max(0.01, min(frame_timeout, deadline - time.monotonic()))
            )
        except EndOfStream:
            ended = True
            break
        except CameraError as exc:
            if time.monotonic() >= deadline - 0.005:
                break  # the window ended while waiting: not a camera problem
            errors += 1
            last_error = str(exc)
            continue
        frames.append(frame)
    for f in frames:
        if f.captured is not None:
            # the frame's arrival on the wall clock, from its monotonic stamp
            arrival_wall = time.time() - (time.monotonic() - f.received)
            latencies.append(arrival_wall - f.captured)
    span = frames[-1].received - frames[0].received
    gaps = [b.received - a.received for a, b in zip(frames, frames[1:], strict=False)]
    gaps_ms = sorted(g * 1000.0 for g in gaps)
    stats = source.stats()
    last = frames[-1]
    result: dict[str, Any] = {
        "source": stats.get("url") or stats.get("source") or stats.get("pattern") or repr(source),
        "seconds": round(time.monotonic() - t_first, 3),
        "frames": len(frames),
        "fps": (len(frames) - 1) / span if span > 0 else 0.0,
        "camera_fps": float(stats.get("fps", 0.0)),
        "width": last.width,
        "height": last.height,
        "first_frame_s": stats.get("first_frame_s", t_first - t_open),
        "latency_s": statistics.median(latencies) if latencies else None,
        "interval_ms": {
            "mean": statistics.fmean(gaps_ms) if gaps_ms else None,
            "p95": gaps_ms[min(len(gaps_ms) - 1, int(0.95 * len(gaps_ms)))] if gaps_ms else None,
            "max": gaps_ms[-1] if gaps_ms else None,
        },
        "skipped": int(last.seq - first.seq + 1 - len(frames)),
        "reconnects": int(stats.get("reconnects", 0)),
        "dropped_parts": int(stats.get("dropped_parts", 0)),
        "bytes": int(stats.get("bytes", 0)),
        "timeouts": errors,
        "ended": ended,
        "last_error": last_error or stats.get("last_error"),
        "snapshot": None,
    }
    if snapshot is not None:
        result["snapshot"] = str(save_frame(last, snapshot))
    return result


def save_frame(frame: Frame, path: str | os.PathLike[str]) -> Path:
    """Write a frame to ``path`` (the original JPEG bytes for .jpg/.jpeg when there are any)."""
    out = Path(path)
    suffix = out.suffix.lower()
    try:
        if frame.jpeg is not None and suffix in (".jpg", ".jpeg"):
            out.write_bytes(frame.jpeg)
        elif not cv2.imwrite(str(out), frame.image):
            raise CameraError(f"--snapshot: cannot write an image to {out} (unknown extension?)")
    except OSError as exc:
        raise CameraError(f"--snapshot: cannot write {out}: {exc}") from exc
    except cv2.error as exc:
        raise CameraError(f"--snapshot: cannot write an image to {out}: {exc}") from exc
    return out
