"""The pose sensor's repeatability on the simulated homing cell, per frame and per measurement
window (a benchmark and test helper: it joins the cell config, the simulator and the procedure)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from cableref.app.cell import default_cell, load_cell
from cableref.base.clock import VirtualClock
from cableref.base.errors import VisionError
from cableref.procedure.measure import measure_window
from cableref.procedure.rig import Rig
from cableref.procedure.scene import record_scene_reference
from cableref.robot.rotation import euler_from_matrix
from cableref.sim.cell import SimCell
from cableref.vision import Pattern, make_sensor, procedure_pose


def measure_repeatability(
    preset: str,
    distance_m: float,
    *,
    frames: int = 30,
    windows: int = 0,
    seed: int = 0,
    pattern: str | None = None,
) -> dict[str, Any]:
    """Measure the pose sensor's repeatability under ``preset`` on the homing cell, with the
    camera ``distance_m`` below the static pattern (``distance_mm`` in the result: from the camera
    to the board's centre, as measured): ``frames`` frames of the :class:`SimCamera`
    (render, wobble, noise, JPEG), each measured by the cell's pose sensor, and then
    ``windows`` measurement phases of the procedure (``measure_window``: the cell's window_s,
    outlier rejection, WMA). Returns the 1-sigma spread of the procedure's ``c`` (mm, camera axes)
    and of the Euler angles of ``R_gp`` (deg): ``per_frame`` and ``window``.

    ``pattern``: a spec instead of the cell's board; ``"scene"``: the textured plane, measured by
    the scene sensor against a reference view recorded first (the plane's distance given)."""
    cfg = load_cell(default_cell("homing"), camera_preset=preset)
    s = cfg.sim
    pattern_z = s.target_position_m[2] + s.platform_part_position_m[2]  # the board is level
    g = s.ground_part_position_m
    cfg = cfg.with_overrides(
        sim=replace(s, seed=seed, ground_part_position_m=(g[0], g[1], pattern_z - distance_m))
    )
    if pattern is not None:
        pat = Pattern.parse(pattern)
        if pat.kind == "scene" and pat.distance is None:
            pat = Pattern.parse(f"scene:{pat.features}:{distance_m * 1000.0:g}")
        cfg = cfg.with_overrides(pattern=pat)
    clock = VirtualClock()
    cell = SimCell(cfg, clock)
    sensor = make_sensor(cfg.camera, cfg.pattern)
    recorder = sensor.reference_recorder()
    if recorder is not None:
        rig = Rig(
            cell.controller,
            cell.camera,
            sensor,
            clock,
            proc=cfg.procedure,
            limits=cfg.limits,
            mounting=cfg.mounting,
        )
        record_scene_reference(rig, recorder)  # the plane's distance is given: no probe move

    def spread(cs: list[Any], Rs: list[Any]) -> dict[str, list[float]]:
        c = np.array(cs) * 1000.0
        e = np.degrees(np.array([euler_from_matrix(R) for R in Rs]))
        return {
            "position_mm": c.std(axis=0, ddof=1).tolist(),
            "angle_deg": e.std(axis=0, ddof=1).tolist(),
        }

    # the board's centre; a scene's: its frame's origin, where the optical axis meets it
    pts = cfg.pattern.object_points.reshape(-1, 3)
    centre = pts.mean(axis=0) if len(pts) else np.zeros(3)
    cs, Rs, rms, centres, missing = [], [], [], [], 0
    for _ in range(frames):
        m = sensor.measure(cell.camera.latest().gray)
        if m is None:
            missing += 1
            continue
        c, R = procedure_pose(m.T_cw, cfg.mounting)
        cs.append(c)
        Rs.append(R)
        rms.append(m.reprojection_rms_px)
        centres.append(m.T_cw[:3, :3] @ centre + m.T_cw[:3, 3])
    if len(cs) < 3:
        raise VisionError(f"pattern found in only {len(cs)} of {frames} frames")
    out: dict[str, Any] = {
        "preset": preset,
        "distance_mm": float(np.linalg.norm(np.mean(centres, axis=0)) * 1000.0),
        "image_size": list(cfg.camera.image_size),
        "frames": frames,
        "missing": missing,
        "reprojection_rms_px": float(np.mean(rms)),
        "per_frame": spread(cs, Rs),
    }
    if windows >= 2:
        p = cfg.procedure
        wc, wR, n = [], [], []
        for _ in range(windows):
            w = measure_window(
                cell.camera,
                sensor,
                clock,
                window_s=p.window_s,
                mounting=cfg.mounting,
                min_frames=p.min_frames,
                max_reprojection_px=p.max_reprojection_px,
            )
            wc.append(w.c)
            wR.append(w.R_gp)
            n.append(w.estimate.n_frames)
        out["window"] = {**spread(wc, wR), "windows": windows, "frames_per_window": n[0]}
    return out
