"""Live calibration: take calibration views from a camera stream as ROS's ``camera_calibration``
does, then calibrate them as ``cableref calibrate`` does with image files.

:func:`capture_views` reads frames from any :class:`~cableref.camera.FrameSource`, finds the
pattern in each, and keeps a frame as a view when the board is still (its corners moved by no more
than ``still_px`` over the last ``still_frames`` detections) and new (its ROS coverage parameters
differ from every view kept; :mod:`cableref.vision.coverage`). It stops when the coverage is
complete (and at least ``min_views`` views are in), at ``max_views``, when a finite source ends, or
at ``timeout_s``. Progress goes to a callback (the command line draws the bars with rich).

It joins a frame source and the vision code, which must not import each other, so it lives here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import CameraError, VisionError
from cableref.camera.base import EndOfStream, FrameSource
from cableref.vision.coverage import (
    MIN_DISTANCE,
    PARAM_NAMES,
    Coverage,
    Stillness,
    corner_motion,
    view_params,
)
from cableref.vision.pattern import Detector, Pattern

MAX_VIEWS = 1000
MAX_TIMEOUT_S = 3600.0

StopReason = Literal["coverage", "views", "end of source", "timeout"]


@dataclass
class LiveSettings:
    """How views are taken; see the module docs."""

    max_views: int | None = None
    min_views: int = 10
    still_frames: int = 3
    still_px: float = 0.5
    min_distance: float = MIN_DISTANCE
    timeout_s: float = 300.0
    frame_timeout_s: float = 5.0
    detector: Detector | None = None
    subpix_window: int | None = 11
    save_dir: Path | None = None

    def check(self) -> None:
        # Upper bounds too: far beyond a real calibration (ROS takes ~40 views), near enough
        # that no value holds a person or the memory of the views for ever.
        for flag, n in (("--views", self.max_views), ("--min-views", self.min_views)):
            if n is not None and n < 3:
                raise VisionError(f"{flag}: need at least 3 views, got {n}")
            if n is not None and n > MAX_VIEWS:
                raise VisionError(f"{flag}: at most {MAX_VIEWS} views, got {n}")
        if not 1 <= self.still_frames <= 1000:
            raise VisionError(f"--still-frames: must be in 1..1000, got {self.still_frames}")
        if not self.still_px > 0:
            raise VisionError(f"--still-px: must be > 0, got {self.still_px}")
        if not 0 < self.timeout_s <= MAX_TIMEOUT_S:
            raise VisionError(
                f"--timeout: must be in (0, {MAX_TIMEOUT_S:g}] s, got {self.timeout_s}"
            )
        if not 0 < self.frame_timeout_s <= MAX_TIMEOUT_S:
            raise VisionError(
                f"frame_timeout_s: must be in (0, {MAX_TIMEOUT_S:g}] s, got {self.frame_timeout_s}"
            )
        if self.save_dir is not None and not self.save_dir.is_dir():
            raise VisionError(f"--save-views: {self.save_dir} is not a folder")


@dataclass
class LiveState:
    """What the display shows after every frame."""

    frames: int = 0
    found: bool = False
    still: bool = False
    motion_px: float = float("inf")
    views: int = 0
    progress: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    complete: bool = False
    elapsed_s: float = 0.0
    event: str = ""  # "view" when this frame was taken as a view, else ""
    last_params: tuple[float, float, float, float] | None = None


@dataclass
class Capture:
    """The views taken (grayscale images, named ``view01``, ...), and why the capture stopped."""

    images: list[NDArray[np.uint8]] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    params: list[tuple[float, float, float, float]] = field(default_factory=list)
    stop_reason: StopReason = "coverage"
    state: LiveState = field(default_factory=LiveState)
    image_size: tuple[int, int] | None = None

    def coverage_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(PARAM_NAMES, self.state.progress, strict=True)}

    def short_bars(self) -> str:
        """The coverage bars that are not full, e.g. ``"y 40 %, skew 10 %"``."""
        return ", ".join(f"{n} {v * 100:.0f} %" for n, v in self.coverage_dict().items() if v < 1.0)


def capture_views(
    source: FrameSource,
    pattern: Pattern,
    settings: LiveSettings,
    on_update: Callable[[LiveState], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> Capture:
    """Take views from ``source`` until one of the stop conditions (module docs) holds.

    The timeout is wall time (``clock``), not the source's clock: it bounds how long a person waits
    in front of the camera, whatever the source. A source that fails (``CameraError``) ends the
    capture with that error; a finite source that ends (``EndOfStream``) ends it normally.
    """
    settings.check()
    coverage = Coverage(min_distance=settings.min_distance)
    still = Stillness(settings.still_frames, settings.still_px)
    cap = Capture()
    state = cap.state
    start = clock()
    last_view = None  # the corners of the view taken in the current pause, if one was
    while True:
        state.elapsed_s = clock() - start
        if state.elapsed_s > settings.timeout_s:
            cap.stop_reason = "timeout"
            break
        try:
            frame = source.latest(timeout=settings.frame_timeout_s)
        except EndOfStream:
            cap.stop_reason = "end of source"
            break
        gray = frame.gray
        h, w = gray.shape
        if cap.image_size is None:
            cap.image_size = (w, h)
        elif cap.image_size != (w, h):
            raise CameraError(
                f"the camera's frames changed size from {cap.image_size[0]}x{cap.image_size[1]} "
                f"to {w}x{h} px during the calibration; fix the camera's mode and start again"
            )
        state.frames += 1
        state.event = ""
        corners = pattern.detect(
            gray, detector=settings.detector, subpix_window=settings.subpix_window
        )
        state.found = corners is not None
        state.still = still.push(corners)
        state.motion_px = still.motion_px
        if corners is None or not state.still:
            last_view = None
        elif last_view is not None and corner_motion(last_view, corners) <= settings.still_px:
            pass  # the pause a view was taken in goes on: one view per pause
        else:
            params = view_params(corners, pattern, (w, h))
            state.last_params = params
            if params is not None and coverage.is_new(params):
                coverage.add(params)
                cap.images.append(gray.copy())
                name = f"view{len(cap.images):02d}"
                cap.names.append(name)
                cap.params.append(params)
                if settings.save_dir is not None:
                    _save(settings.save_dir / f"{name}.png", gray)
                state.event = "view"
                last_view = corners
        state.views = len(cap.images)
        state.progress = coverage.progress()
        state.complete = coverage.complete
        if on_update is not None:
            on_update(state)
        if state.complete and state.views >= settings.min_views:
            cap.stop_reason = "coverage"
            break
        if settings.max_views is not None and state.views >= settings.max_views:
            cap.stop_reason = "views"
            break
    state.elapsed_s = clock() - start
    return cap


def _save(path: Path, gray: NDArray[np.uint8]) -> None:
    # PNG: lossless, so the positional form of `cableref calibrate` redoes the same calibration
    if not cv2.imwrite(str(path), gray):
        raise VisionError(f"{path}: cannot write the view")


def check_enough(cap: Capture, settings: LiveSettings) -> None:
    """Refuse to calibrate a capture that stopped short: a timeout, or a source that ended with
    fewer than 3 views. The message says what is missing and how to go on."""
    saved = (
        f"; the views taken are in {settings.save_dir}"
        if settings.save_dir is not None and cap.images
        else ""
    )
    if cap.stop_reason == "timeout":
        raise VisionError(
            f"calibrate: timed out after {settings.timeout_s:g} s with {len(cap.images)} views "
            f"(coverage short: {cap.short_bars() or 'none'}"
            + (f"; {settings.min_views} views wanted" if not cap.short_bars() else "")
            + "); no camera file written. Move the board through the short ones (x, y: across "
            "the image; size: nearer; skew: tilted), holding it still at each pose, or give "
            "--views N to stop at N views, or a longer --timeout" + saved
        )
    if len(cap.images) < 3:
        raise VisionError(
            f"calibrate: the source ended with {len(cap.images)} views of {cap.state.frames} "
            "frames, need at least 3 still, different views of the board"
            + (
                " (a folder of single stills needs --still-frames 1)"
                if cap.state.frames and cap.stop_reason == "end of source"
                else ""
            )
            + saved
        )


def capture_summary(cap: Capture) -> dict[str, Any]:
    """The JSON fields of a live capture."""
    return {
        "stop_reason": cap.stop_reason,
        "frames": cap.state.frames,
        "coverage": cap.coverage_dict(),
        "coverage_complete": bool(cap.state.complete),
        "elapsed_s": float(cap.state.elapsed_s),
        "view_params": {
            n: dict(zip(PARAM_NAMES, (float(v) for v in p), strict=True))
            for n, p in zip(cap.names, cap.params, strict=True)
        },
    }
