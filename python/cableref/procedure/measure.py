"""The measurement phase (paper section 4.2): frames over a window, a pose per frame, bad frames
rejected, a weighted moving average; the result in the procedure's terms ``(c, R_gp)``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cableref.base.arrays import F64
from cableref.base.clock import Clock
from cableref.base.domain import Mounting
from cableref.base.errors import CablerefError, InputError, ProcedureError
from cableref.camera.base import FrameSource
from cableref.robot.rotation import log
from cableref.vision import PoseEstimate, PoseSensor, aggregate


@dataclass(frozen=True)
class Measurement:
    """One measurement phase: ``c`` (m) and ``R_gp`` with their spread and frame counts."""

    c: F64
    R_gp: F64
    estimate: PoseEstimate
    t_start: float
    t_end: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "c_m": self.c.tolist(),
            "R_gp": self.R_gp.tolist(),
            "t_start": self.t_start,
            "t_end": self.t_end,
            **{k: v for k, v in self.estimate.to_dict().items() if k != "T_cw"},
        }


def measure_window(
    source: FrameSource,
    sensor: PoseSensor,
    clock: Clock,
    *,
    window_s: float,
    mounting: Mounting,
    min_frames: int = 5,
    max_reprojection_px: float = 1.0,
    frame_timeout_s: float = 5.0,
    fresh_after: float | None = None,
    fallback_settle_s: float = 2.0,
    early_stop: tuple[float, float] | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> Measurement:
    """Collect frames for ``window_s`` on ``clock`` and aggregate them.

    ``fresh_after``: frames the camera *captured* before this time (its ``captured`` stamp, on the
    procedure's clock) are stale, they show the platform still moving: skipped, and the window
    starts with the first fresh frame (at most ``frame_timeout_s`` later); a source without such
    stamps makes it wait ``fallback_settle_s`` instead. ``early_stop``:
    ``(position_mm, angle_deg)``: end the window as soon as the standard error of every position
    component and every angle is below these (after ``min_frames`` frames). Raises
    ``ProcedureError`` ("pattern lost") when fewer than ``min_frames`` usable frames remain, and
    when the camera gives no frame within ``frame_timeout_s``.
    """
    if not (math.isfinite(window_s) and window_s > 0):
        raise InputError(f"window_s: must be > 0, got {window_s}")
    t0 = clock.now()
    if fresh_after is not None:
        while True:
            frame = _next(source, frame_timeout_s)
            if frame.captured is None or abs(frame.captured - clock.now()) > 600.0:
                # No capture stamps on this clock (a real camera's own clock): wait instead.
                clock.sleep(fallback_settle_s)
                frame = _next(source, frame_timeout_s)
                break
            if frame.captured >= fresh_after:
                break
            if clock.now() - t0 > frame_timeout_s:
                raise ProcedureError(
                    f"camera: no fresh frame within {frame_timeout_s} s after the motion"
                )
        t0 = clock.now()
        first = [sensor.measure(frame.gray)]
    else:
        first = []
    t_end = t0 + window_s
    ms = first
    while clock.now() < t_end:
        ms.append(sensor.measure(_next(source, frame_timeout_s).gray))
        if on_frame is not None:
            on_frame(len(ms))
        if early_stop is not None and len(ms) >= max(min_frames, 5) and _precise(ms, *early_stop):
            break
    try:
        est = aggregate(ms, max_reprojection_px=max_reprojection_px, min_frames=min_frames)
    except CablerefError as exc:
        why = sensor.last_reason
        raise ProcedureError(
            f"pattern lost: {exc}" + (f"; last frame: {why}" if why else "")
        ) from exc
    c, R = est.procedure_pose(mounting)
    return Measurement(
        c=np.asarray(c), R_gp=np.asarray(R), estimate=est, t_start=t0, t_end=clock.now()
    )


def _next(source: FrameSource, timeout: float) -> Any:
    try:
        return source.latest(timeout)
    except CablerefError as exc:
        raise ProcedureError(f"camera: {exc}") from exc


def _precise(ms: list[Any], position_mm: float, angle_deg: float) -> bool:
    """Whether the standard error of the frames' poses is below the given bounds."""
    good = [m for m in ms if m is not None]
    if len(good) < 5:
        return False
    t = np.array([m.T_cw[:3, 3] for m in good]) * 1000.0
    R0 = good[0].T_cw[:3, :3]
    rv = np.degrees(np.array([log(m.T_cw[:3, :3] @ R0.T) for m in good]))
    n = len(good)
    se_t = t.std(axis=0, ddof=1) / math.sqrt(n)
    se_r = rv.std(axis=0, ddof=1) / math.sqrt(n)
    return bool(np.all(se_t < position_mm) and np.all(se_r < angle_deg))
