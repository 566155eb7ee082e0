"""The measurement phase: stale frames skipped by their capture stamps, the window ended early
once precise enough, and the fallback for a camera without stamps (simulated camera, rendered
frames through JPEG, virtual clock)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from _procedure_common import fast_cfg
from cableref.app.runtime import CellRuntime, open_cell
from cableref.base.clock import RealClock
from cableref.base.errors import ProcedureError
from cableref.camera import FolderSource
from cableref.procedure.measure import measure_window


@pytest.fixture(scope="module")
def rt() -> CellRuntime:
    return open_cell(fast_cfg(), fast=True)


def window(rt: CellRuntime, source: object = None, **kw: object):  # type: ignore[no-untyped-def]
    args: dict[str, object] = {"window_s": 2.5, "mounting": rt.config.mounting, "min_frames": 5}
    args.update(kw)
    return measure_window(source or rt.source, rt.sensor, rt.clock, **args)  # type: ignore[arg-type]


@pytest.mark.slow
def test_full_window_without_early_stop(rt: CellRuntime) -> None:
    m = window(rt)
    fps = rt.config.sim.fps
    assert m.t_end - m.t_start == pytest.approx(2.5, abs=1.5 / fps)
    assert m.estimate.n_frames >= 0.9 * 2.5 * fps


def test_early_stop_ends_the_window_once_precise(rt: CellRuntime) -> None:
    # A quarter of the thresholds (0.025 mm, 0.0025 deg): the default camera gets there in a few
    # frames, far before the 2.5 s window is over.
    m = window(rt, early_stop=(0.025, 0.0025))
    n = m.estimate.n_frames
    assert 5 <= n < 40 and m.t_end - m.t_start < 1.5
    # what it promised: the standard error of the kept frames is below the bounds
    assert np.all(m.estimate.std_mm / math.sqrt(n) < 0.025 * 1.2)
    assert np.all(m.estimate.std_deg / math.sqrt(n) < 0.0025 * 1.2)
    # bounds no camera reaches: the whole window is used
    m = window(rt, early_stop=(1e-9, 1e-9))
    assert m.t_end - m.t_start == pytest.approx(2.5, abs=1.5 / rt.config.sim.fps)


@pytest.mark.slow
def test_stale_frames_are_skipped(rt: CellRuntime) -> None:
    # Frames captured before `fresh_after` show the platform still moving: the window starts with
    # the first frame captured after it (here 1 s ahead; the camera's delay is 1.5 s).
    fresh = rt.clock.now() + 1.0
    t0 = rt.clock.now()
    m = window(rt, window_s=0.5, fresh_after=fresh)
    delay = rt.config.sim.delay_s
    # its capture time is >= fresh, so it arrived at least the delay later
    assert m.t_start >= fresh + delay - 1e-9
    assert m.t_start - t0 < 1.0 + delay + 2.0 / rt.config.sim.fps
    # a fresh frame that never comes within frame_timeout_s: a clear error, not a hang
    with pytest.raises(ProcedureError, match="no fresh frame"):
        window(rt, fresh_after=rt.clock.now() + 100.0, frame_timeout_s=3.0)


@pytest.mark.slow
def test_camera_without_capture_stamps_waits_instead(rt: CellRuntime, tmp_path: Path) -> None:
    # Image files carry no capture stamp: the window waits the fallback settle time first (on the
    # wall clock, as a real camera without stamps would run).
    for i in range(8):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), rt.source.latest(5.0).image)
    src = FolderSource(str(tmp_path / "*.png"), loop=True)
    clock = RealClock()
    t0 = clock.now()
    m = measure_window(
        src,
        rt.sensor,
        clock,
        window_s=1.0,  # room for slow frames on a busy machine: the test is of the wait
        mounting=rt.config.mounting,
        fresh_after=t0,
        fallback_settle_s=0.5,
    )
    assert m.t_start - t0 >= 0.5
    assert m.estimate.n_frames >= 5
