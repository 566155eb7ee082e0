"""The camera's latency: how long its image lags behind the platform (``cableref camera latency``).

A small probe move along an axis of H_O and back, repeated: every move is a checked septic
trajectory (the cable limits and the workspace, before anything moves), its size saturated at
``procedure.saturation_position_mm`` and inside the envelope. While it runs, every frame's pose is
measured; the frames on the slope of the move (between 10 % and 90 % of the way, as the image
shows it against the rest poses before and after) give each a latency: when the frame arrived
minus when the septic law had the platform at that fraction. The median over those frames is the
move's latency; over the moves, the median and the spread.

Settle mode "still" counts only the frames arriving this long after a move ended, so that no frame
it measures shows the platform still moving.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cableref.base.arrays import F64
from cableref.base.errors import CablerefError, InputError, ProcedureError
from cableref.procedure.controller import plan_move
from cableref.procedure.measure import arrival
from cableref.procedure.rig import Rig
from cableref.robot.trajectory import Trajectory, septic
from cableref.vision.filters import procedure_pose

AXES = ("x", "y", "z")
#: The part of the move (fractions of the way) whose frames time it: the slope, where a frame's
#: noise is a small error in time.
SLOPE = (0.1, 0.9)
#: After the image has shown the move half done: wait this long past the move's end before the
#: frames count as the rest at the new pose (an elastic platform rings for a while).
RING_S = 0.7
#: The rest pose is the median of the frames over this long (and at least REST_FRAMES frames).
REST_S = 0.5
REST_FRAMES = 5
#: The move must show in the image as at least this many times the frames' noise, and at least
#: this fraction of the commanded size.
MIN_SNR = 10.0
MIN_SHOWN_FRACTION = 0.5

# The septic law s(tau) tabulated for its inverse (monotonic on [0, 1]).
_TAU = np.linspace(0.0, 1.0, 4001)
_S = np.array([septic(float(t))[0] for t in _TAU])


class LatencyError(ProcedureError):
    """The probe move did not show in the image as it should (not seen, too small, too fast)."""


@dataclass
class LatencyResult:
    """The latency of each probe move (s) and what the probe was."""

    samples_s: list[float]
    probe_mm: float
    axis: str
    move_s: float
    #: How far each move showed in the image (mm) and the frames' noise along it (mm, 1 sigma).
    shown_mm: list[float] = field(default_factory=list)
    noise_mm: list[float] = field(default_factory=list)
    saturated: bool = False

    @property
    def latency_s(self) -> float:
        return float(statistics.median(self.samples_s))

    @property
    def spread_s(self) -> float:
        return float(statistics.stdev(self.samples_s)) if len(self.samples_s) > 1 else 0.0

    def to_dict(self) -> dict[str, Any]:
        ms = [v * 1000.0 for v in self.samples_s]
        return {
            "latency_ms": self.latency_s * 1000.0,
            "spread_ms": self.spread_s * 1000.0,
            "min_ms": min(ms),
            "max_ms": max(ms),
            "samples_ms": ms,
            "probe_mm": self.probe_mm,
            "saturated": self.saturated,
            "axis": self.axis,
            "move_s": self.move_s,
            "shown_mm": self.shown_mm,
            "noise_mm": self.noise_mm,
        }


def _septic_inverse(f: float) -> float:
    return float(np.interp(f, _S, _TAU))


@dataclass
class _Prober:
    rig: Rig
    max_latency_s: float
    progress: Callable[[str], None] | None = None

    def _pose_mm(self, timeout: float) -> tuple[float, F64 | None]:
        """One frame: when it arrived and the position c (mm) it shows (None: no pattern)."""
        try:
            frame = self.rig.source.latest(timeout)
        except CablerefError as exc:
            raise ProcedureError(f"camera: {exc}") from exc
        t = arrival(frame, self.rig.clock)
        m = self.rig.sensor.measure(frame.gray)
        if m is None or m.reprojection_rms_px > self.rig.proc.max_reprojection_px:
            return t, None
        c, _ = procedure_pose(m.T_cw, self.rig.mounting)
        return t, np.asarray(c, np.float64) * 1000.0

    def rest(self) -> list[F64]:
        """The frames of the rest before the first move."""
        out: list[F64] = []
        t0 = self.rig.clock.now()
        misses = 0
        while len(out) < REST_FRAMES or self.rig.clock.now() - t0 < REST_S:
            _, c = self._pose_mm(self.rig.proc.frame_timeout_s)
            if c is None:
                misses += 1
                if misses > 10 * REST_FRAMES:
                    raise LatencyError("camera latency: the pattern is not in view (at rest)")
                continue
            out.append(c)
        return out

    def leg(
        self, traj: Trajectory, before: list[F64], expected_mm: float
    ) -> tuple[float, list[F64], float, float]:
        """Run one probe move, timing it in the image: its latency (s), the rest frames after
        it, how far it showed (mm) and the frames' noise along it (mm)."""
        c0 = np.median(np.array(before), axis=0)
        T = traj.duration
        t_start = self.rig.clock.now()
        self.rig.controller.move_along(traj)
        frames: list[tuple[float, F64]] = []
        crossed: float | None = None
        deadline = t_start + T + self.max_latency_s
        misses = 0
        while True:
            t, c = self._pose_mm(self.rig.proc.frame_timeout_s)
            if t > deadline + T + RING_S + REST_S + 2.0:
                raise LatencyError(
                    f"camera latency: the pattern was not found in {misses} frames during the "
                    f"probe move and after it, up to max_latency_s = {self.max_latency_s:g} s"
                )
            if c is None:
                misses += 1
                continue
            frames.append((t, c))
            if crossed is None:
                if float(np.linalg.norm(c - c0)) >= 0.5 * expected_mm:
                    crossed = t
                elif t > deadline:
                    raise LatencyError(
                        f"camera latency: the image did not show the {expected_mm:g} mm probe "
                        f"move (not half of it) within {self.max_latency_s:g} s of its end: is "
                        "the camera watching this cell's pattern, and does the platform move?"
                    )
            elif t >= crossed + T / 2 + RING_S + REST_S:
                n_rest = sum(tt >= crossed + T / 2 + RING_S for tt, _ in frames)
                if n_rest >= REST_FRAMES:
                    break
        self.rig.controller.wait_idle(T + self.rig.proc.frame_timeout_s)
        assert crossed is not None
        rest_from = crossed + T / 2 + RING_S
        after = [c for tt, c in frames if tt >= rest_from]
        c1 = np.median(np.array(after), axis=0)
        d = c1 - c0
        shown = float(np.linalg.norm(d))
        u = d / shown if shown > 0 else d
        noise = float(
            max(np.std([u @ c for c in before], ddof=1), np.std([u @ c for c in after], ddof=1))
        )
        if shown < MIN_SHOWN_FRACTION * expected_mm or shown < MIN_SNR * noise:
            raise LatencyError(
                f"camera latency: the {expected_mm:g} mm probe move showed as {shown:.3f} mm in "
                f"the image, with {noise:.3f} mm of noise per frame: too small to time; give a "
                "larger --probe-mm"
            )
        lat = []
        for t, c in frames:
            if t >= rest_from:
                break
            f = float(u @ (c - c0)) / shown
            if SLOPE[0] <= f <= SLOPE[1]:
                lat.append(t - (t_start + T * _septic_inverse(f)))
        if not lat:
            raise LatencyError(
                f"camera latency: no frame showed the {T:.2f} s probe move midway (the camera "
                "gives too few frames a second): give a longer --probe-s"
            )
        return float(statistics.median(lat)), after, shown, noise


def measure_latency(
    rig: Rig,
    *,
    probe_mm: float = 2.0,
    axis: str = "x",
    repeats: int = 3,
    probe_s: float = 1.0,
    max_latency_s: float = 10.0,
    progress: Callable[[str], None] | None = None,
) -> LatencyResult:
    """The camera's latency of ``rig`` from ``repeats`` probe moves of ``probe_mm`` along
    ``axis`` of H_O and back (each lasting at least ``probe_s``), from the commanded pose, which
    the platform is back at in the end. Both moves are planned and checked (``rig.limits``)
    before anything moves; the size is saturated at ``proc.saturation_position_mm`` and must be
    inside the envelope. The caller halts the controller on an exception
    (:func:`~cableref.procedure.run.halting_on_error`); a probe move the image does not show is
    followed by the move back before :class:`LatencyError` is raised."""
    controller, proc, limits = rig.controller, rig.proc, rig.limits
    if axis not in AXES:
        raise InputError(f"--axis: must be one of {', '.join(AXES)}, got {axis!r}")
    if not (math.isfinite(probe_mm) and probe_mm > 0):
        raise InputError(f"--probe-mm: must be > 0, got {probe_mm:g}")
    if not 1 <= repeats <= 100:
        raise InputError(f"--repeat: must be in 1..100, got {repeats}")
    if not (math.isfinite(probe_s) and 0 < probe_s <= 60):
        raise InputError(f"--probe-s: must be in (0, 60], got {probe_s:g}")
    if not (math.isfinite(max_latency_s) and 0 < max_latency_s <= 600):
        raise InputError(f"max_latency_s: must be in (0, 600], got {max_latency_s:g}")
    size = min(probe_mm, proc.saturation_position_mm)
    if size > proc.max_total_correction_mm:
        raise InputError(
            f"--probe-mm: {size:g} mm is past the envelope, "
            f"procedure.max_total_correction_mm = {proc.max_total_correction_mm:g}"
        )
    start = controller.commanded_pose()
    probe = start.copy()
    probe[AXES.index(axis)] += size / 1000.0
    min_s = max(proc.min_move_s, probe_s)
    out = plan_move(controller, probe, limits=limits, min_duration=min_s)
    back = Trajectory(controller.robot, probe, start, limits=limits, min_duration=min_s)
    back.check(0.001)
    prober = _Prober(rig, max_latency_s, progress)
    result = LatencyResult(
        samples_s=[], probe_mm=size, axis=axis, move_s=out.duration, saturated=size < probe_mm
    )
    before = prober.rest()
    for k in range(repeats):
        for leg, traj in (("out", out), ("back", back)):
            try:
                lat, before, shown, noise = prober.leg(traj, before, size)
            except LatencyError:
                if leg == "out":
                    controller.wait_idle(traj.duration + proc.frame_timeout_s)
                    controller.move_along(back)
                    controller.wait_idle(back.duration + proc.frame_timeout_s)
                raise
            result.samples_s.append(lat)
            result.shown_mm.append(shown)
            result.noise_mm.append(noise)
            if progress is not None:
                progress(
                    f"probe {k + 1}/{repeats} {leg}: {lat * 1000:.1f} ms "
                    f"({shown:.3f} mm in the image)"
                )
    return result


__all__ = ["AXES", "LatencyError", "LatencyResult", "measure_latency"]
