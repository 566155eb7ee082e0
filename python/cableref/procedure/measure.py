"""The measurement phase (paper section 4.2): frames over a window, a pose per frame, bad frames
rejected, a weighted moving average; the result in the procedure's terms ``(c, R_gp)``."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cableref.base.arrays import F64
from cableref.base.clock import Clock
from cableref.base.domain import Mounting
from cableref.base.errors import CablerefError, ConfigError, InputError, ProcedureError
from cableref.camera.base import Frame, FrameSource
from cableref.robot.rotation import log
from cableref.vision import PoseEstimate, PoseSource, aggregate
from cableref.vision.measurement import PoseMeasurement

#: settle_mode "still": the frames in a row count as still when every position component (camera
#: axes) and every small rotation spans at most this many noise sigmas over them. The range of 4
#: Gaussian samples exceeds 4.5 sigma in about 0.6 % of cases, so a resting platform is seen
#: still at once in nearly every try, and a ringing one is not.
STILL_RANGE_SIGMAS = 4.5
#: The smallest noise the stillness test assumes (mm, deg): a noise-free image (a simulated
#: camera without noise) is still when its poses agree to this.
STILL_NOISE_FLOOR = (1e-4, 1e-5)
#: A frame whose arrival stamp (``Frame.received``) is this far from the procedure's clock is on
#: another clock: its arrival is taken as the time ``latest`` returned it.
_SAME_CLOCK_S = 60.0


class NotStill(ProcedureError):
    """settle_mode "still": the measured pose did not hold still within the sensor's noise in
    time (a ringing platform, a shaking camera mount, the pattern lost)."""


class MeasurementStopped(ProcedureError):
    """A stop was requested (the live view's HALT) while the measurement ran: it ends at the
    next frame instead of running its window to the end."""


def no_capture_stamps() -> ConfigError:
    """The refusal of settle_mode "timestamps" for a camera whose frames carry no capture time."""
    return ConfigError(
        "procedure.settle_mode = 'timestamps' (--quick-measure) needs the camera's capture "
        "stamps, but this camera's frames carry none: use settle_mode = 'still' "
        "(--settle still), which needs none, or 'fixed'"
    )


@dataclass(frozen=True)
class StillSettle:
    """settle_mode "still" for one measurement: frames arriving before ``after`` (the end of the
    move plus the camera's latency, on the procedure's clock) are not counted; the window starts
    with the first ``frames`` frames in a row whose poses span at most
    :data:`STILL_RANGE_SIGMAS` times the sensor's per-frame noise (``noise_mm`` in camera axes,
    ``noise_deg`` small rotations about them, 1 sigma), and those frames are its first frames.
    :class:`NotStill` when none has come by ``after + timeout_s``."""

    after: float
    noise_mm: tuple[float, float, float]
    noise_deg: tuple[float, float, float]
    frames: int = 4
    timeout_s: float = 10.0

    def bounds(self) -> tuple[F64, F64]:
        """The largest still span of the position (mm) and of the rotation (deg) components."""
        mm = np.maximum(np.asarray(self.noise_mm, np.float64), STILL_NOISE_FLOOR[0])
        deg = np.maximum(np.asarray(self.noise_deg, np.float64), STILL_NOISE_FLOOR[1])
        return STILL_RANGE_SIGMAS * mm, STILL_RANGE_SIGMAS * deg


@dataclass
class SettleReport:
    """How a measurement's settle went (settle_mode "still"): for the log and the messages."""

    mode: str
    waited_s: float = 0.0
    skipped: int = 0
    unsteady: int = 0
    missing: int = 0
    span_mm: list[float] = field(default_factory=list)
    span_deg: list[float] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dict(vars(self))


@dataclass(frozen=True)
class Measurement:
    """One measurement phase: ``c`` (m) and ``R_gp`` with their spread and frame counts.

    ``t_called``: when the phase began, before any wait for fresh frames; ``t_start``: the
    window's first frame; ``t_end``: its last (the procedure's clock)."""

    c: F64
    R_gp: F64
    estimate: PoseEstimate
    t_start: float
    t_end: float
    t_called: float
    #: settle_mode "still": how the settle before this window went.
    settle: SettleReport | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "c_m": self.c.tolist(),
            "R_gp": self.R_gp.tolist(),
            "t_called": self.t_called,
            "t_start": self.t_start,
            "t_end": self.t_end,
            **{k: v for k, v in self.estimate.to_dict().items() if k != "T_cw"},
            **({"settle": self.settle.to_dict()} if self.settle is not None else {}),
        }


def _measure(source: FrameSource, sensor: PoseSource, frame: Frame) -> PoseMeasurement | None:
    """``sensor.measure(frame)``, then tell a camera that decodes regions which rectangle the next
    frame needs (``region_hint``, None for a whole frame): a tracked board is decoded alone."""
    m = sensor.measure(frame)
    set_hint = getattr(source, "set_region_hint", None)  # a camera's option, not the protocol's
    if callable(set_hint):
        set_hint(sensor.region_hint())
    return m


def measure_window(
    source: FrameSource,
    sensor: PoseSource,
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
    require_stamps: bool = False,
    still: StillSettle | None = None,
    stop_requested: Callable[[], bool] | None = None,
) -> Measurement:
    """Collect frames for ``window_s`` on ``clock`` and aggregate them.

    ``stop_requested``: asked before every frame; once it says True, :class:`MeasurementStopped`
    ends the measurement there (waits for fresh or still frames included).

    ``fresh_after``: frames the camera *captured* before this time (its ``captured`` stamp, on the
    procedure's clock) are stale, they show the platform still moving: skipped, and the window
    starts with the first fresh frame (at most ``frame_timeout_s`` later); a source without such
    stamps makes it wait ``fallback_settle_s`` instead. ``early_stop``:
    ``(position_mm, angle_deg)``: end the window as soon as the standard error of every position
    component and every angle is below these (after ``min_frames`` frames). Raises
    ``ProcedureError`` ("pattern lost") when fewer than ``min_frames`` usable frames remain, and
    when the camera gives no frame within ``frame_timeout_s``.

    ``require_stamps`` (settle_mode "timestamps"): a frame without a capture stamp is refused
    with a ``ConfigError`` naming ``settle_mode``, rather than settled some other way.
    ``still`` (settle_mode "still", instead of ``fresh_after``): the window starts once the pose
    has held still (:class:`StillSettle`), with those frames; :class:`NotStill` when it has not
    in time.
    """
    if not (math.isfinite(window_s) and window_s > 0):
        raise InputError(f"window_s: must be > 0, got {window_s}")

    def frame_of(timeout: float) -> Frame:
        if stop_requested is not None and stop_requested():
            raise MeasurementStopped("stop requested during the measurement")
        frame = _next(source, timeout)
        if require_stamps and frame.captured is None:
            raise no_capture_stamps()
        return frame

    t_called = t0 = clock.now()
    settle: SettleReport | None = None
    first: list[PoseMeasurement | None]
    if still is not None:
        first, t0, settle = wait_still(
            source,
            sensor,
            clock,
            still,
            frame_timeout_s,
            max_reprojection_px,
            stop_requested=stop_requested,
        )
    elif fresh_after is not None:
        while True:
            frame = frame_of(frame_timeout_s)
            if frame.captured is None or abs(frame.captured - clock.now()) > 600.0:
                # Capture stamps on another clock (a real camera's own clock): wait instead.
                clock.sleep(fallback_settle_s)
                frame = frame_of(frame_timeout_s)
                break
            if frame.captured >= fresh_after:
                break
            if clock.now() - t0 > frame_timeout_s:
                raise ProcedureError(
                    f"camera: no fresh frame within {frame_timeout_s} s after the motion"
                )
        t0 = clock.now()
        first = [_measure(source, sensor, frame)]
    else:
        first = []
    t_end = t0 + window_s
    ms = first
    while clock.now() < t_end:
        ms.append(_measure(source, sensor, frame_of(frame_timeout_s)))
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
        c=np.asarray(c),
        R_gp=np.asarray(R),
        estimate=est,
        t_start=t0,
        t_end=clock.now(),
        t_called=t_called,
        settle=settle,
    )


def arrival(frame: Frame, clock: Clock) -> float:
    """When ``frame`` arrived, on ``clock``: its ``received`` stamp when that is on the same
    clock (the sources of cableref and the simulated camera), else now."""
    now = clock.now()
    r = frame.received
    return r if math.isfinite(r) and 0.0 <= now - r < _SAME_CLOCK_S else now


def pose_spans(ms: Sequence[PoseMeasurement]) -> tuple[F64, F64]:
    """How far the poses of ``ms`` spread: the range of each position component (mm, camera axes)
    and of each small rotation about the camera axes (deg, relative to the first)."""
    t = np.array([m.T_cw[:3, 3] for m in ms]) * 1000.0
    R0 = ms[0].T_cw[:3, :3]
    rv = np.degrees(np.array([log(m.T_cw[:3, :3] @ R0.T) for m in ms]))
    return np.ptp(t, axis=0), np.ptp(rv, axis=0)


def wait_still(
    source: FrameSource,
    sensor: PoseSource,
    clock: Clock,
    still: StillSettle,
    frame_timeout_s: float = 5.0,
    max_reprojection_px: float = 1.0,
    *,
    stop_requested: Callable[[], bool] | None = None,
) -> tuple[list[PoseMeasurement | None], float, SettleReport]:
    """The first ``still.frames`` frames in a row, arriving after ``still.after``, whose poses
    are still (:class:`StillSettle`); with the arrival of the first of them and how it went.
    Frames that arrive earlier are skipped unmeasured; a frame without the pattern (or above
    ``max_reprojection_px``) breaks the row. :class:`NotStill` once ``still.after +
    still.timeout_s`` has passed, naming the spread of the last frames against the bounds."""
    if still.frames < 2:
        raise InputError(f"still_frames: must be >= 2, got {still.frames}")
    lim_mm, lim_deg = still.bounds()
    deadline = still.after + still.timeout_s
    row: deque[tuple[float, PoseMeasurement]] = deque(maxlen=still.frames)
    rep = SettleReport(mode="still")
    span_mm = span_deg = None
    while True:
        if stop_requested is not None and stop_requested():
            raise MeasurementStopped("stop requested while waiting for the pose to hold still")
        frame = _next(source, frame_timeout_s)
        t = arrival(frame, clock)
        if t < still.after:
            rep.skipped += 1
            continue
        if t > deadline:
            raise NotStill(_not_still_message(still, rep, span_mm, span_deg, lim_mm, lim_deg))
        m = _measure(source, sensor, frame)
        if m is None or m.reprojection_rms_px > max_reprojection_px:
            rep.missing += 1
            row.clear()
            continue
        row.append((t, m))
        if len(row) < still.frames:
            continue
        span_mm, span_deg = pose_spans([p for _, p in row])
        if np.all(span_mm <= lim_mm) and np.all(span_deg <= lim_deg):
            break
        rep.unsteady += 1
    t_first = row[0][0]
    rep.waited_s = t_first - still.after
    rep.span_mm, rep.span_deg = span_mm.tolist(), span_deg.tolist()
    return [p for _, p in row], t_first, rep


def _not_still_message(
    still: StillSettle,
    rep: SettleReport,
    span_mm: F64 | None,
    span_deg: F64 | None,
    lim_mm: F64,
    lim_deg: F64,
) -> str:
    head = (
        f"settle still: the pose did not hold still within the sensor's noise for "
        f"{still.frames} frames in a row within still_timeout_s = {still.timeout_s:g} s"
    )
    if span_mm is None or span_deg is None:
        return head + (
            f": the pattern was not found in {rep.missing} of the frames since the latency"
        )
    mm = ", ".join(f"{v:.4f}" for v in span_mm)
    deg = ", ".join(f"{v:.5f}" for v in span_deg)
    return head + (
        f": the last frames spread [{mm}] mm and [{deg}] deg, still is at most "
        f"[{', '.join(f'{v:.4f}' for v in lim_mm)}] mm and "
        f"[{', '.join(f'{v:.5f}' for v in lim_deg)}] deg ({STILL_RANGE_SIGMAS:g} sigma of the "
        f"sensor's noise); {rep.unsteady} rows moving, {rep.missing} frames without the pattern"
    )


def _next(source: FrameSource, timeout: float) -> Frame:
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
