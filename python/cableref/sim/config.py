"""``[sim]`` of a cell: the simulated cell (its ground truth plays the paper's laser tracker)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from cableref.base.checks import bounded, check_fields
from cableref.base.domain import PLANT_KINDS, Mounting
from cableref.base.errors import ConfigError
from cableref.robot import Robot
from cableref.vision import Camera, Pattern


@dataclass(frozen=True)
class SimConfig:
    """``[sim]``: the simulated cell (its ground truth plays the paper's laser tracker).

    It checks itself when built (:mod:`cableref.base.checks`): every field's default and bounds
    are written here once; a value outside them is a ``ConfigError`` naming ``sim.FIELD``. The
    upper bounds are far beyond any real camera, near enough that no accepted value makes a run
    hang or exhaust memory (``fps = 1e6`` did)."""

    seed: int = bounded(0, 0, 2**32 - 1, lo_closed=True)  # numpy's seeds are >= 0
    target_position_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    target_orientation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drift_mm: tuple[float, float, float] | None = None
    drift_deg: tuple[float, float, float] | None = None
    anchor_sigma_mm: float = bounded(3.0, lo_closed=True)
    pulley_radius_sigma_mm: float = bounded(2.0, lo_closed=True)
    length_offset_sigma_mm: float = bounded(2.0, lo_closed=True)
    stretch_strain: float = bounded(3e-4, lo_closed=True)
    rog_error_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ground_part_position_m: tuple[float, float, float] = (0.0, 0.0, 0.2)
    platform_part_position_m: tuple[float, float, float] = (-0.1044, -0.06525, -0.3)
    platform_part_orientation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_std: float = bounded(1.5, lo_closed=True)
    blur_px: float = bounded(0.8, lo_closed=True)
    jpeg_quality: int = bounded(85, 1, 100, lo_closed=True)
    delay_s: float = bounded(1.5, 0.0, 60.0, lo_closed=True)
    fps: float = bounded(30.0, hi=240.0)
    #: Whether the camera stamps each frame with its capture time (``Frame.captured``); false:
    #: frames carry none (None), as most USB and IP cameras' do.
    capture_stamps: bool = True
    #: Camera preset (cableref.sim.camera_presets): "default" (the cell as written) or "paper"
    #: (the paper's wireless camera: 640 x 480, JPEG, noise, blur, wobble, vibration).
    camera: str = "default"
    #: Per-frame wobble of the image: a random shift (px) and roll (deg), 1 sigma.
    jitter_px: float = bounded(0.0, lo_closed=True)
    jitter_roll_deg: float = bounded(0.0, lo_closed=True)
    #: After every move, the pose the camera sees oscillates about the settled one (elastic
    #: cables): amplitude (mm) along the last motion, frequency, envelope time constant.
    vibration_mm: float = bounded(0.0, lo_closed=True)
    vibration_hz: float = bounded(3.0, hi=1000.0)
    vibration_decay_s: float = bounded(0.15, hi=60.0)
    #: The fraction of the pattern hidden for the whole run (0 to 0.9): a grey sheet on the
    #: board covers it along the board's x axis from its -x edge (a ChArUco board still gives
    #: the corners it shows; a chessboard is then lost).
    occlusion_fraction: float = bounded(0.0, 0.0, 0.9, lo_closed=True)
    #: A moving occluder between the camera and the scene: a dark vertical bar this fraction of
    #: the image wide (0: none), crossing the image left to right every ``occluder_period_s``.
    occluder_width: float = bounded(0.0, 0.0, 0.9, lo_closed=True)
    occluder_period_s: float = bounded(8.0, 0.1, 3600.0, lo_closed=True)
    #: The ground truth's physics (docs/DESIGN.md, "The physical plant"): "rigid" (the constant
    #: ``stretch_strain`` above), "elastic" or "catenary" (the platform in static equilibrium on
    #: elastic cables, sagging ones for "catenary"; the scripted ``vibration_*`` is then
    #: replaced by the modes of the stiffness matrix). The IPAnema 3 defaults and their sources
    #: are in ``cableref.sim.plant``.
    plant: str = "rigid"
    cable_ea_n: float = bounded(2.4e5, 0.0, 1e18)
    cable_weight_n_per_m: float = bounded(0.095, 0.0, 1e3, lo_closed=True)
    #: The tension of the cables when the drums' length counters were zeroed (N): the unstrained
    #: length delivered for a commanded length ``l`` is ``l / (1 + pretension / EA)``.
    cable_pretension_n: float = bounded(400.0, 0.0, 1e6, lo_closed=True)
    platform_mass_kg: float = bounded(30.0, 0.0, 1e5)
    platform_com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    platform_inertia_kg_m2: tuple[float, float, float] = (6.3, 0.8, 5.7)
    payload_mass_kg: float = bounded(0.0, 0.0, 1e5, lo_closed=True)
    payload_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Winch and pulley friction: the delivered length lags the commanded one by up to this
    #: (mm, per cable, seeded), on the side it last came from (0: off).
    hysteresis_mm: float = bounded(0.0, 0.0, 100.0, lo_closed=True)
    #: Creep of the fibre: unstrained strain per hour per kN of tension (0: off; seeded per cable).
    creep_per_h_per_kn: float = bounded(0.0, 0.0, 1.0, lo_closed=True)
    #: The frame's temperature drift (K per hour, seeded; 0: off) and its expansion coefficient.
    thermal_drift_k_per_h: float = bounded(0.0, 0.0, 100.0, lo_closed=True)
    frame_expansion_per_k: float = bounded(1.2e-5, 0.0, 1e-3, lo_closed=True)
    #: Modal damping ratio of the platform's own vibration (physical plants): the default 0.35
    #: gives the lowest IPAnema 3 mode (about 3 Hz) the envelope of the paper camera preset's
    #: scripted vibration (0.15 s), which was tuned to the paper's measured repeatability; the
    #: winches' position control, not the fibre, damps a CDPR's platform most.
    vibration_damping_ratio: float = bounded(0.35, 0.0, 1.0, hi_open=True)

    def __post_init__(self) -> None:
        check_fields(self, "sim")
        if self.plant not in PLANT_KINDS:
            raise ConfigError(
                f"sim.plant: must be one of {', '.join(PLANT_KINDS)}, got {self.plant!r}"
            )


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
