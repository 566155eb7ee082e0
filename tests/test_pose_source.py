"""The pose sensor interface (:class:`cableref.vision.PoseSource`): a third-party sensor works with
the measurement window, the board and the scene sensor implement it without subclassing each
other, and the live view's wrappers forward every member explicitly (composition, no
``__getattr__``)."""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
import pytest

from _procedure_common import FACADE, fast_cfg
from cableref.app.runtime import open_cell
from cableref.base.clock import VirtualClock
from cableref.base.errors import ProcedureError
from cableref.camera.base import Frame, FrameSource
from cableref.procedure.controller import Controller, GuardedController
from cableref.procedure.measure import measure_window
from cableref.procedure.run import record_target
from cableref.ui.live import WatchedSensor, WatchedSource
from cableref.vision import (
    Camera,
    Pattern,
    PoseMeasurement,
    PoseSensor,
    PoseSource,
    ReferenceRecorder,
    SceneSensor,
    make_sensor,
)
from cableref.vision.measurement import pose_matrix

CAM = Camera(
    np.array([[800.0, 0.0, 32.0], [0.0, 800.0, 24.0], [0.0, 0.0, 1.0]]), np.zeros(5), (64, 48)
)
PAT = Pattern.parse("chessboard:9x6:25")
TVEC = np.array([0.01, -0.02, 0.8])


def members(protocol: type) -> set[str]:
    """The public members a protocol declares (its methods, properties and attributes)."""
    names = {n for n in vars(protocol) if not n.startswith("_")}
    return names | {n for n in getattr(protocol, "__annotations__", {}) if not n.startswith("_")}


class TickSource:
    """A camera of 30 frames/s on a virtual clock (blank images), that decodes regions: it keeps
    every hint it is told."""

    def __init__(self, clock: VirtualClock) -> None:
        self.clock = clock
        self.seq = 0
        self.hints: list[tuple[int, int, int, int] | None] = []

    def latest(self, timeout: float = 5.0) -> Frame:
        self.clock.sleep(1.0 / 30.0)
        self.seq += 1
        t = self.clock.now()
        return Frame.from_gray(np.zeros((48, 64), np.uint8), self.seq, t, captured=t)

    def set_region_hint(self, rect: tuple[int, int, int, int] | None) -> None:
        self.hints.append(rect)

    def stats(self) -> dict[str, Any]:
        return {"fps": 30.0, "frames": self.seq}

    def close(self) -> None:
        pass

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class LaserSensor:
    """A third-party pose source (no cableref base class): a fixed pose with a little noise per
    frame, every fifth frame lost; it hints a region while it tracks, and needs no reference."""

    def __init__(self, camera: Camera, pattern: Pattern) -> None:
        self.camera = camera
        self.pattern = pattern
        self.last_reason: str | None = None
        self.tracking = True
        self.frames = 0
        self.resets = 0

    @property
    def needs_reference(self) -> bool:
        return False

    def measure(self, image: object) -> PoseMeasurement | None:
        self.frames += 1
        if self.frames % 5 == 0:
            self.last_reason = "the laser spot left the target"
            return None
        self.last_reason = None
        noise = np.random.default_rng(self.frames).normal(0.0, 1e-5, 3)
        rvec, tvec = np.zeros(3), TVEC + noise
        return PoseMeasurement(
            T_cw=pose_matrix(rvec, tvec),
            rvec=rvec,
            tvec=tvec,
            reprojection_rms_px=0.1,
            n_corners=54,
            covariance=np.eye(6) * 1e-10,
            image_points=np.zeros((54, 2)),
            object_points=np.zeros((54, 3)),
        )

    def reset_tracking(self) -> None:
        self.resets += 1

    def region_hint(self) -> tuple[int, int, int, int] | None:
        return (8, 8, 40, 32) if self.last_reason is None else None

    def reference_recorder(self) -> ReferenceRecorder | None:
        return None

    def with_reference(self, reference: Mapping[str, Any] | None) -> PoseSource:
        return self


class Blind(LaserSensor):
    def measure(self, image: object) -> PoseMeasurement | None:
        self.last_reason = "the laser spot left the target"
        return None


def test_a_third_party_pose_source_measures_a_window() -> None:
    clock = VirtualClock()
    source = TickSource(clock)
    sensor: PoseSource = LaserSensor(CAM, PAT)  # statically checked: `mypy tests/...`
    assert isinstance(sensor, PoseSource)
    m = measure_window(source, sensor, clock, window_s=1.0, mounting="camera_fixed", min_frames=5)
    assert np.allclose(m.c, TVEC, atol=1e-4) and np.allclose(m.R_gp, np.eye(3))
    assert m.estimate.n_frames >= 20
    # the camera was told the sensor's region after every frame, the whole frame after a loss
    assert len(source.hints) == m.estimate.n_total
    assert source.hints.count(None) == m.estimate.n_total // 5
    assert (8, 8, 40, 32) in source.hints
    # lost in every frame: "pattern lost" quotes its reason
    with pytest.raises(ProcedureError, match="pattern lost.*laser spot left"):
        measure_window(source, Blind(CAM, PAT), clock, window_s=0.3, mounting="camera_fixed")


def test_the_board_and_the_scene_sensor_are_pose_sources_of_their_own() -> None:
    board, scene = make_sensor(CAM, PAT), make_sensor(CAM, "scene")
    assert isinstance(board, PoseSensor) and isinstance(scene, SceneSensor)
    assert not isinstance(scene, PoseSensor) and not isinstance(board, SceneSensor)
    for s in (board, scene):
        assert isinstance(s, PoseSource)
        assert members(PoseSource) <= set(dir(s))
    # the neutral answers of a board: no reference view, no binding
    assert not board.needs_reference and board.reference_recorder() is None
    assert board.with_reference(None) is board and board.tracking
    # a scene: a reference view to record, to bind; its whole frame is read
    assert scene.needs_reference and scene.reference_recorder() is scene
    assert isinstance(scene.reference_recorder(), ReferenceRecorder)
    assert scene.region_hint() is None and scene.tracking
    assert not SceneSensor(CAM, "scene", tracking=False).tracking


class Probe:
    """An inner pose source that records every call that reaches it."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, object]] = []
        self.camera = CAM
        self.pattern = PAT
        self.last_reason: str | None = "not yet"
        self.tracking = False
        self.bound: Probe | None = None
        self.recorder = object()

    @property
    def needs_reference(self) -> bool:
        self.calls.append(("needs_reference", None))
        return True

    def measure(self, image: object) -> PoseMeasurement | None:
        self.calls.append(("measure", image))
        self.last_reason = "lost in the probe"
        return None

    def reset_tracking(self) -> None:
        self.calls.append(("reset_tracking", None))

    def region_hint(self) -> tuple[int, int, int, int] | None:
        self.calls.append(("region_hint", None))
        return (1, 2, 3, 4)

    def reference_recorder(self) -> ReferenceRecorder | None:
        self.calls.append(("reference_recorder", None))
        return self.recorder  # type: ignore[return-value]

    def with_reference(self, reference: Mapping[str, Any] | None) -> PoseSource:
        self.calls.append(("with_reference", reference))
        if reference is None:
            return self
        self.bound = Probe()
        return self.bound


def test_the_watched_sensor_defines_every_member_of_the_protocol_itself() -> None:
    for wrapper, protocol in [
        (WatchedSensor, PoseSource),
        (WatchedSource, FrameSource),
        (GuardedController, Controller),
    ]:
        assert "__getattr__" not in vars(wrapper), wrapper
        missing = members(protocol) - set(vars(wrapper))
        assert not missing, f"{wrapper.__name__} does not define {sorted(missing)}"
        assert inspect.getmro(wrapper)[1:] == (object,), "a wrapper by composition"
    assert members(PoseSource) >= {
        "camera",
        "pattern",
        "last_reason",
        "tracking",
        "needs_reference",
        "measure",
        "reset_tracking",
        "region_hint",
        "reference_recorder",
        "with_reference",
    }


def test_the_watched_sensor_forwards_every_capability_to_the_inner_one() -> None:
    inner = Probe()
    seen: list[object] = []
    w = WatchedSensor(inner, seen.append)
    assert isinstance(w, PoseSource)
    assert w.camera is CAM and w.pattern is PAT and w.tracking is False
    assert w.needs_reference and ("needs_reference", None) in inner.calls
    assert w.measure("img") is None and seen == [None] and ("measure", "img") in inner.calls
    assert w.last_reason == "lost in the probe"
    w.reset_tracking()
    assert ("reset_tracking", None) in inner.calls
    assert w.region_hint() == (1, 2, 3, 4) and ("region_hint", None) in inner.calls
    assert w.reference_recorder() is inner.recorder
    # a reference reaches the inner sensor; the bound sensor is watched too
    assert w.with_reference(None) is w
    bound = w.with_reference({"view": 1})
    assert ("with_reference", {"view": 1}) in inner.calls
    assert isinstance(bound, WatchedSensor) and bound.inner is inner.bound
    bound.measure("img2")
    assert seen == [None, None] and inner.bound is not None
    assert ("measure", "img2") in inner.bound.calls


def test_a_watched_board_hints_the_inner_sensors_region() -> None:
    inner = PoseSensor(CAM, PAT)
    w = WatchedSensor(inner, lambda m: None)
    assert w.region_hint() is None is inner.region_hint()  # nothing tracked yet
    assert not w.needs_reference and w.reference_recorder() is None
    assert w.with_reference(None) is w


@pytest.mark.slow
def test_a_scene_target_is_recorded_through_the_watched_sensor(tmp_path: Path) -> None:
    # the reference view is recorded by the inner scene sensor and measured through the wrapper
    cfg = fast_cfg(FACADE, window_s=0.5).with_overrides(pattern=Pattern.parse("scene:orb:400"))
    rt = open_cell(cfg, fast=True)
    seen: list[PoseMeasurement | None] = []
    watched = WatchedSensor(rt.sensor, seen.append)
    target = record_target("t", rt.rig.with_sensor(watched))
    assert target.extra["scene"]["scale_source"] == "given"
    assert len(seen) >= 5 and all(m is not None for m in seen)
    bound = watched.with_reference(target.extra["scene"])
    assert isinstance(bound, WatchedSensor) and isinstance(bound.inner, SceneSensor)
    assert bound.inner is not rt.sensor and bound.measure(rt.source.latest().gray) is not None
