"""Recording the reference view of a scene target (``pattern = "scene"``, see
:mod:`cableref.vision.scene`): the view itself, then the plane's distance by a probe move.

The reference image is the mean of a few frames (less noise to track against). The platform then
makes a **probe move**: a pure translation of ``probe_m`` along x of H_O and back. For a pure
translation the homography between the reference view and the probe view is ``I + t n^T / d``
with ``|t|`` the length the robot moved (the sensor part on the platform translates by it,
whichever it is), so ``d = probe_m / |t / d|`` and the plane's normal ``n`` come out of it
(:func:`cableref.vision.homography.distance_from_probe`). The median over the probe frames is kept.
The normal is always measured so (``normal_source = "probe"``, never assumed facing the camera:
a plane tilted by a few degrees and taken as square bends every pose); a distance the user gave
(``scene:orb:400``) replaces only the measured scale (``scale_source = "given"``).
"""

from __future__ import annotations

import numpy as np

from cableref.base.errors import ProcedureError, VisionError
from cableref.camera.base import FrameSource
from cableref.procedure.controller import move_to
from cableref.procedure.rig import Rig
from cableref.vision.homography import distance_from_probe
from cableref.vision.scene import SceneReference, build_reference
from cableref.vision.sensor import ReferenceRecorder

#: Frames averaged into the reference image, and measured at the probe pose.
REFERENCE_FRAMES = 8
PROBE_FRAMES = 8
#: The probe move's length (m) along x of H_O.
PROBE_M = 0.02


def _frames(source: FrameSource, n: int, timeout_s: float) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        try:
            out.append(source.latest(timeout_s).gray)
        except Exception as exc:  # a camera failure, named
            raise ProcedureError(f"camera: {exc}") from exc
    return out


def record_scene_reference(
    rig: Rig, sensor: ReferenceRecorder, *, probe_m: float = PROBE_M
) -> SceneReference:
    """The reference view at the current pose of ``rig``, with its plane (the probe move within
    ``rig.limits``); ``sensor`` (the rig's pose source's
    :meth:`~cableref.vision.sensor.PoseSource.reference_recorder`) measures against it from then
    on. Raises VisionError for a scene that cannot be a reference (too little or a repeated
    texture) and ProcedureError ("pattern lost") when the probe view does not match. The
    reference's normal is the probe move's (``normal_source = "probe"``); its distance the
    probe's, or the pattern's when it gives one (``scale_source = "given"``)."""
    source, clock, controller = rig.source, rig.clock, rig.controller
    proc, limits = rig.proc, rig.limits
    frames = _frames(source, REFERENCE_FRAMES, proc.frame_timeout_s)
    mean = np.clip(np.rint(np.mean(np.asarray(frames, dtype=np.float32), axis=0)), 0, 255)
    ref = build_reference(sensor.camera, mean.astype(np.uint8), sensor.features)
    given = sensor.pattern.distance
    sensor.use(ref)  # the plane at 1 m for now: the probe's homography needs only the view
    start = controller.commanded_pose()
    probe = start.copy()
    probe[0] += probe_m
    move_to(controller, probe, limits=limits)
    clock.sleep(proc.settle_s)
    found: list[tuple[float, np.ndarray]] = []
    reasons: list[str] = []
    for gray in _frames(source, PROBE_FRAMES, proc.frame_timeout_s):
        mt = sensor.tracked_homography(gray)
        if mt is None:
            reasons.append(sensor.last_reason or "lost")
            continue
        try:
            d, n, _ = distance_from_probe(mt.H, mt.m1, probe_m)
        except VisionError as exc:
            reasons.append(str(exc))
            continue
        found.append((d, n))
    move_to(controller, start, limits=limits)
    clock.sleep(proc.settle_s)
    if len(found) < 3:
        why = reasons[-1] if reasons else "no frame"
        raise ProcedureError(
            f"pattern lost: the probe move's view ({probe_m * 1000:g} mm along x) gave the plane "
            f"in only {len(found)} of {PROBE_FRAMES} frames ({why})"
        )
    ds = np.array([f[0] for f in found])
    ns = np.array([f[1] for f in found])
    k = int(np.argsort(ds)[len(ds) // 2])
    n = np.median(ns, axis=0)
    if given is not None:
        ref = ref.with_plane(n, given, scale_source="given", normal_source="probe")
    else:
        ref = ref.with_plane(
            n, float(ds[k]), scale_source="probe", probe_length_m=probe_m, normal_source="probe"
        )
    sensor.use(ref)
    return ref
