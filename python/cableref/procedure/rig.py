"""What a run is given: the cell's controller, camera and pose sensor, its clock, and the settings
the procedure works with.

Every procedure entry point (:func:`~cableref.procedure.run.run_reference`,
:func:`~cableref.procedure.run.record_target`, :func:`~cableref.procedure.run.measure`,
:func:`~cableref.procedure.rog.estimate_rog`, :func:`~cableref.procedure.latency.measure_latency`,
:func:`~cableref.procedure.scene.record_scene_reference`) takes one :class:`Rig` instead of these
seven or eight separate arguments. A cell's runtime builds it (``CellRuntime.rig`` in
:mod:`cableref.app.runtime`); code of its own (a test, a bench) builds one directly.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from cableref.base.clock import Clock
from cableref.base.domain import MOUNTINGS, Mounting
from cableref.base.errors import InputError
from cableref.camera.base import FrameSource
from cableref.procedure.config import ProcedureConfig
from cableref.procedure.controller import Controller
from cableref.robot.trajectory import MotionLimits
from cableref.vision import PoseSource


@dataclass(frozen=True)
class Rig:
    """The hardware of a run (or its simulation) and the settings it runs with.

    ``controller`` drives the platform, ``source`` gives the camera's frames, ``sensor`` measures
    the pattern's (or the scene's) pose in them, ``clock`` times everything (a virtual clock for
    the simulator in process). ``proc`` is the cell's ``[procedure]``, ``limits`` its ``[limits]``
    (every move is planned within them), ``mounting`` which sensor part is on the platform.
    ``camera_latency_s``: how long the camera's image lags behind the platform (``[camera]
    latency_ms``, measured by ``cableref camera latency``); None: not measured (settle_mode
    "still" then assumes ``proc.settle_s``)."""

    controller: Controller
    source: FrameSource
    sensor: PoseSource
    clock: Clock
    proc: ProcedureConfig
    limits: MotionLimits
    mounting: Mounting
    camera_latency_s: float | None = None

    def __post_init__(self) -> None:
        if self.mounting not in MOUNTINGS:
            raise InputError(
                f"mounting: must be one of {', '.join(MOUNTINGS)}, got {self.mounting!r}"
            )
        if not isinstance(self.proc, ProcedureConfig):
            raise InputError(f"proc: expected a ProcedureConfig, got {type(self.proc).__name__}")
        if not isinstance(self.limits, MotionLimits):
            raise InputError(f"limits: expected MotionLimits, got {type(self.limits).__name__}")
        lat = self.camera_latency_s
        if lat is not None and (
            isinstance(lat, bool) or not isinstance(lat, int | float) or not 0.0 <= lat < 1e9
        ):
            raise InputError(f"camera_latency_s: must be a number >= 0 or None, got {lat!r}")

    def with_sensor(self, sensor: PoseSource) -> Rig:
        """The same rig with another pose sensor (a scene sensor bound to a target's view)."""
        return replace(self, sensor=sensor)


__all__ = ["Rig"]
