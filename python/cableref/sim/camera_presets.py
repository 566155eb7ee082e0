"""Camera presets of the simulated cell: ``[sim] camera = "default" | "paper"``.

``default`` is the cell file as written: its ``[camera]`` intrinsics and its ``[sim]`` image keys.

``paper`` is an honest stand-in for the paper's inexpensive wireless IP camera (section 4: a
D-Link DCS-935L streaming MJPEG over Wi-Fi; repeatability "0.1 mm per position component, 0.01 to
0.1 deg per angle" at 400 to 600 mm): 640 x 480 with a wide cheap lens (the pattern still fills
about half the width at 500 mm), heavier noise, blur and JPEG, 15 fps, the paper's 1.5 s wireless
delay, a per-frame wobble of the image (the plastic mount and the rolling shutter: a random
sub-pixel shift and roll of every frame) and a decaying platform vibration after every move
(elastic cables). The figures were tuned until ``benches/bench_repeatability.py`` *measured* the
paper's repeatability; they are not assumed anywhere.

The preset replaces the ``[camera]`` intrinsics (of the simulator *and* of the procedure, which
must use the same camera) and the ``[sim]`` keys in :data:`PRESET_KEYS`; the tuning keys
``jitter_*`` and ``vibration_*`` given in the same ``[sim]`` table win over the preset (so
``vibration_mm = 0.0`` turns the vibration off).
"""

from __future__ import annotations

from typing import Any

from cableref.vision import Camera

CAMERA_PRESETS = ("default", "paper")

#: ``[sim]`` keys a preset may set (besides the intrinsics).
PRESET_KEYS = (
    "noise_std",
    "blur_px",
    "jpeg_quality",
    "fps",
    "delay_s",
    "jitter_px",
    "jitter_roll_deg",
    "vibration_mm",
    "vibration_hz",
    "vibration_decay_s",
)
#: Of those, the ones a ``[sim]`` table may still set under a preset.
TUNING_KEYS = ("jitter_px", "jitter_roll_deg", "vibration_mm", "vibration_hz", "vibration_decay_s")

#: The paper preset's intrinsics: 640 x 480, f = 600 px (about 56 deg across), a cheap lens.
PAPER_INTRINSICS: dict[str, Any] = {
    "camera_matrix": [[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]],
    "dist_coeffs": [-0.12, 0.04, 0.0, 0.0, 0.0],
    "image_size": (640, 480),
}

PAPER_SIM: dict[str, Any] = {
    "noise_std": 6.0,  # grey levels, before JPEG: a small sensor's read noise in indoor light
    "blur_px": 1.5,
    "jpeg_quality": 40,  # a Wi-Fi MJPEG stream
    "fps": 15.0,
    "delay_s": 1.5,  # the paper's average wireless delay
    "jitter_px": 0.04,  # per-frame image shift, 1 sigma per axis
    "jitter_roll_deg": 0.01,  # per-frame image roll about the principal point, 1 sigma
    "vibration_mm": 0.3,  # amplitude right after a move
    "vibration_hz": 3.0,
    # Envelope time constant. With the 1.5 s delay, a fixed 2 s settle leaves the camera's first
    # frame 0.5 s after the move (11 um left); settle_mode "timestamps" 0.3 s (40 um, then gone).
    "vibration_decay_s": 0.15,
}


def preset_camera(name: str) -> Camera | None:
    """The intrinsics of preset ``name`` (None: the cell's own)."""
    return Camera(**PAPER_INTRINSICS) if name == "paper" else None


def preset_sim(name: str) -> dict[str, Any]:
    """The ``[sim]`` values of preset ``name`` (empty: the cell's own)."""
    return dict(PAPER_SIM) if name == "paper" else {}


def measure_repeatability(
    preset: str,
    distance_m: float,
    *,
    frames: int = 30,
    windows: int = 0,
    seed: int = 0,
) -> dict[str, Any]:
    """Measure the pose sensor's repeatability under ``preset`` on the homing cell, with the
    camera ``distance_m`` below the static pattern (``distance_mm`` in the result: from the camera
    to the board's centre, as measured): ``frames`` frames of the :class:`SimCamera`
    (render, wobble, noise, JPEG), each measured by the :class:`PoseSensor`, and then
    ``windows`` measurement phases of the procedure (``measure_window``: the cell's window_s,
    outlier rejection, WMA). Returns the 1-sigma spread of the procedure's ``c`` (mm, camera axes)
    and of the Euler angles of ``R_gp`` (deg): ``per_frame`` and ``window``."""
    from dataclasses import replace

    import numpy as np

    from cableref.config import default_cell, load_cell
    from cableref.procedure.measure import measure_window
    from cableref.rotation import euler_from_matrix
    from cableref.sim.cell import SimCell
    from cableref.sim.clock import VirtualClock
    from cableref.vision import PoseSensor, procedure_pose

    cfg = load_cell(default_cell("homing"), camera_preset=preset)
    s = cfg.sim
    pattern_z = s.target_position_m[2] + s.platform_part_position_m[2]  # the board is level
    g = s.ground_part_position_m
    cfg = cfg.with_overrides(
        sim=replace(s, seed=seed, ground_part_position_m=(g[0], g[1], pattern_z - distance_m))
    )
    clock = VirtualClock()
    cell = SimCell(cfg, clock)
    sensor = PoseSensor(cfg.camera, cfg.pattern)

    def spread(cs: list[Any], Rs: list[Any]) -> dict[str, list[float]]:
        c = np.array(cs) * 1000.0
        e = np.degrees(np.array([euler_from_matrix(R) for R in Rs]))
        return {
            "position_mm": c.std(axis=0, ddof=1).tolist(),
            "angle_deg": e.std(axis=0, ddof=1).tolist(),
        }

    centre = cfg.pattern.object_points.reshape(-1, 3).mean(axis=0)  # the board's centre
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
        raise RuntimeError(f"pattern found in only {len(cs)} of {frames} frames")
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
