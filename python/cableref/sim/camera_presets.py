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
