"""``[sim]`` of a cell: the simulated cell (its ground truth plays the paper's laser tracker)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from cableref.base.domain import Mounting
from cableref.robot import Robot
from cableref.vision import Camera, Pattern


@dataclass(frozen=True)
class SimConfig:
    """``[sim]``: the simulated cell (its ground truth plays the paper's laser tracker)."""

    seed: int = 0
    target_position_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    target_orientation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drift_mm: tuple[float, float, float] | None = None
    drift_deg: tuple[float, float, float] | None = None
    anchor_sigma_mm: float = 3.0
    pulley_radius_sigma_mm: float = 2.0
    length_offset_sigma_mm: float = 2.0
    stretch_strain: float = 3e-4
    rog_error_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ground_part_position_m: tuple[float, float, float] = (0.0, 0.0, 0.2)
    platform_part_position_m: tuple[float, float, float] = (-0.1044, -0.06525, -0.3)
    platform_part_orientation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_std: float = 1.5
    blur_px: float = 0.8
    jpeg_quality: int = 85
    delay_s: float = 1.5
    fps: float = 30.0
    #: Whether the camera stamps each frame with its capture time (``Frame.captured``); false:
    #: frames carry none (None), as most USB and IP cameras' do.
    capture_stamps: bool = True
    #: Camera preset (cableref.sim.camera_presets): "default" (the cell as written) or "paper"
    #: (the paper's wireless camera: 640 x 480, JPEG, noise, blur, wobble, vibration).
    camera: str = "default"
    #: Per-frame wobble of the image: a random shift (px) and roll (deg), 1 sigma.
    jitter_px: float = 0.0
    jitter_roll_deg: float = 0.0
    #: After every move, the pose the camera sees oscillates about the settled one (elastic
    #: cables): amplitude (mm) along the last motion, frequency, envelope time constant.
    vibration_mm: float = 0.0
    vibration_hz: float = 3.0
    vibration_decay_s: float = 0.15
    #: The fraction of the pattern hidden for the whole run (0 to 0.9): a grey sheet on the
    #: board covers it along the board's x axis from its -x edge (a ChArUco board still gives
    #: the corners it shows; a chessboard is then lost).
    occlusion_fraction: float = 0.0
    #: A moving occluder between the camera and the scene: a dark vertical bar this fraction of
    #: the image wide (0: none), crossing the image left to right every ``occluder_period_s``.
    occluder_width: float = 0.0
    occluder_period_s: float = 8.0


class SimSetup(Protocol):
    """What the simulated cell is built from: the parts of a cell config it reads (the cell
    config of :mod:`cableref.app.cell` is one; the simulator does not depend on that layer)."""

    @property
    def path(self) -> Path: ...
    @property
    def robot(self) -> Robot: ...
    @property
    def camera(self) -> Camera: ...
    @property
    def pattern(self) -> Pattern: ...
    @property
    def mounting(self) -> Mounting: ...
    @property
    def r_og_deg(self) -> tuple[float, float, float]: ...
    @property
    def sim(self) -> SimConfig: ...
