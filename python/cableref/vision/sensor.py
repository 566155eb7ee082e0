"""What the procedure needs of a pose sensor: the :class:`PoseSource` protocol, with its optional
capabilities made explicit, and :func:`make_sensor`, the sensor of a pattern.

Two implementations, neither a subclass of the other: :class:`~cableref.vision.pose.PoseSensor`
(a printed board: chessboard or ChArUco) and :class:`~cableref.vision.scene.SceneSensor` (a planar
textured surface against a reference view). A wrapper (the live view's ``WatchedSensor``) holds
one and forwards every member explicitly. Every implementation has every member: a sensor without
a capability answers it neutrally (no region to hint, no reference view needed), so nobody asks
what kind of sensor it is.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

from cableref.vision.camera_model import Camera
from cableref.vision.measurement import PoseMeasurement
from cableref.vision.pattern import Pattern
from cableref.vision.pose import PoseSensor
from cableref.vision.scene import ReferenceRecorder, SceneSensor


@runtime_checkable
class PoseSource(Protocol):
    """A calibrated camera's pose sensor: one image in, the pose of the pattern frame in the
    camera frame out (what the measurement window, the procedure, the live view and the app use).

    The optional capabilities are members every implementation has, with a neutral answer when it
    lacks the capability:

    - tracking between frames (``tracking``, :meth:`reset_tracking`): a sensor that does not
      track answers False and ignores the reset;
    - region hints (:meth:`region_hint`): None, the whole frame, when the sensor cannot say which
      part of the next frame it reads;
    - reference views (``needs_reference``, :meth:`reference_recorder`, :meth:`with_reference`):
      a sensor whose frame is defined by a view recorded with the target (a scene) needs one; a
      printed pattern does not (False, None, and ``with_reference`` returns the sensor itself).
    """

    @property
    def camera(self) -> Camera:
        """The calibrated camera the images come from."""
        ...

    @property
    def pattern(self) -> Pattern:
        """The pattern measured (a board, or ``scene``)."""
        ...

    @property
    def last_reason(self) -> str | None:
        """Why the last :meth:`measure` found no pose (None after a pose): the "pattern lost"
        reason a measurement window reports."""
        ...

    @property
    def tracking(self) -> bool:
        """Whether the sensor follows the pattern from the last frame's pose (instead of finding
        it afresh in every frame)."""
        ...

    @property
    def needs_reference(self) -> bool:
        """True when the sensor measures against a reference view recorded with the target (a
        scene: :meth:`reference_recorder` is not None, and a target is bound with
        :meth:`with_reference`)."""
        ...

    def measure(self, image: object) -> PoseMeasurement | None:
        """The pose in one image (an array or a camera frame), or None when the pattern is not
        found (``last_reason`` says why)."""
        ...

    def reset_tracking(self) -> None:
        """Forget the last frame: the next one is measured afresh."""
        ...

    def region_hint(self) -> tuple[int, int, int, int] | None:
        """The rectangle ``(x0, y0, x1, y1)`` of the next frame the sensor reads, or None for the
        whole frame (what a camera that decodes regions is told)."""
        ...

    def reference_recorder(self) -> ReferenceRecorder | None:
        """The sensor's side of recording a target's reference view, or None when it needs none
        (a printed pattern defines its own frame)."""
        ...

    def with_reference(self, reference: Mapping[str, Any] | None) -> PoseSource:
        """The sensor that measures against a target's reference view (its ``extra["scene"]``):
        this sensor itself when it needs none; a VisionError when it needs one and there is
        none."""
        ...


def make_sensor(camera: Camera, pattern: Pattern | str) -> PoseSource:
    """The pose sensor of a pattern: a :class:`~cableref.vision.scene.SceneSensor` for ``scene``,
    else a :class:`~cableref.vision.pose.PoseSensor`."""
    pat = Pattern.parse(pattern) if isinstance(pattern, str) else pattern
    if pat.kind == "scene":
        return SceneSensor(camera, pat)
    return PoseSensor(camera, pat)


__all__ = ["PoseSource", "make_sensor"]
