"""Recording a target: a full measurement phase at the current pose (and, for a scene, its
reference view first)."""

from __future__ import annotations

from typing import Any

from cableref.procedure.measure import measure_window
from cableref.procedure.rig import Rig
from cableref.procedure.scene import record_scene_reference
from cableref.procedure.targets import Target

#: Called with the loop's measure and end records as they are written (the command line's


def record_target(
    name: str,
    rig: Rig,
    *,
    cell: str = "",
    window_s: float | None = None,
) -> Target:
    """A full measurement phase of ``rig`` at the current pose, as a :class:`Target` (not yet
    stored).

    With a scene sensor (``pattern = "scene"``) the reference view is recorded first, with the
    plane's distance from a probe move (within ``rig.limits``; :mod:`cableref.procedure.scene`)
    unless the pattern gives it; the target's ``c*``, ``R_gp*`` are then measured against it and
    the reference is stored in its ``extra["scene"]``. ``rig.sensor`` measures against it
    afterwards."""
    source, sensor, clock, controller = rig.source, rig.sensor, rig.clock, rig.controller
    proc, mounting = rig.proc, rig.mounting
    w = proc.window_s if window_s is None else window_s
    extra: dict[str, Any] = {}
    recorder = sensor.reference_recorder()
    if recorder is not None:
        ref = record_scene_reference(rig, recorder)
        extra["scene"] = ref.to_dict()
    m = measure_window(
        source,
        sensor,
        clock,
        window_s=w,
        mounting=mounting,
        min_frames=proc.min_frames,
        max_reprojection_px=proc.max_reprojection_px,
        frame_timeout_s=proc.frame_timeout_s,
    )
    return Target(
        name=name,
        c_m=m.c.tolist(),
        R_gp=m.R_gp.tolist(),
        commanded_pose=controller.commanded_pose().tolist(),
        mounting=mounting,
        pattern=sensor.pattern.canonical_spec,
        camera=sensor.camera.to_dict(),
        spread={
            "std_mm": m.estimate.std_mm.tolist(),
            "std_deg": m.estimate.std_deg.tolist(),
            "reprojection_rms_px": m.estimate.reprojection_rms_px,
        },
        n_frames=m.estimate.n_frames,
        cell=cell,
        extra=extra,
    )


__all__ = ["record_target"]
