"""The measurement phase (paper section 4.2): frames over a window, a pose per frame, bad frames
rejected, a weighted moving average; the result in the procedure's terms ``(c, R_gp)``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cableref._arrays import F64
from cableref.camera.base import FrameSource
from cableref.errors import CablerefError, ProcedureError
from cableref.sim.clock import Clock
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
    mounting: str,
    min_frames: int = 5,
    max_reprojection_px: float = 1.0,
    frame_timeout_s: float = 5.0,
    not_before: float | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> Measurement:
    """Collect frames for ``window_s`` on ``clock`` and aggregate them.

    Frames received before ``not_before`` (on the source's clock) are skipped as stale. Raises
    ``ProcedureError`` ("pattern lost") when fewer than ``min_frames`` usable frames remain, and
    when the camera gives no frame within ``frame_timeout_s``.
    """
    if not (math.isfinite(window_s) and window_s > 0):
        raise CablerefError(f"window_s: must be > 0, got {window_s}")
    t0 = clock.now()
    t_end = t0 + window_s
    ms = []
    while clock.now() < t_end:
        try:
            frame = source.latest(frame_timeout_s)
        except CablerefError as exc:
            raise ProcedureError(f"camera: {exc}") from exc
        if not_before is not None and frame.received < not_before:
            continue
        ms.append(sensor.measure(frame.gray))
        if on_frame is not None:
            on_frame(len(ms))
    try:
        est = aggregate(ms, max_reprojection_px=max_reprojection_px, min_frames=min_frames)
    except CablerefError as exc:
        raise ProcedureError(f"pattern lost: {exc}") from exc
    c, R = est.procedure_pose(mounting)
    return Measurement(
        c=np.asarray(c), R_gp=np.asarray(R), estimate=est, t_start=t0, t_end=clock.now()
    )
