# Hand-written stubs of the Rust extension (checked by `python -m mypy.stubtest cableref._core`).
from typing import ClassVar, Self, final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "JPEG_REGION_DECODE",
    "Broyden",
    "CorrectionParams",
    "EnvelopeBreach",
    "Incident",
    "PoseError",
    "RunStatus",
    "Step",
    "StepKind",
    "Strategy",
    "Supervisor",
    "Verdict",
    "apply_step",
    "geodesic_step",
    "kabsch",
    "paper_step",
    "Robot",
    "Sampler",
    "Trajectory",
    "septic",
    "catenary_span",
    "decode_gray_region",
    "elementary",
    "equilibrium",
    "euler_from_matrix",
    "exp_rotation",
    "log_rotation",
    "matrix_from_euler",
    "matrix_from_quaternion",
    "platform_wrench",
    "pose_error",
    "quaternion_from_matrix",
]

_F = NDArray[np.float64]

@final
class Robot:
    @staticmethod
    def from_toml_str(text: str) -> Robot: ...
    @staticmethod
    def from_parts(
        name: str,
        base: _F,
        platform: _F,
        pulley_radius: _F,
        pulley_axis: _F,
        pulley_ref: _F,
        length_limits: _F,
        workspace_min: _F | None = None,
        workspace_max: _F | None = None,
        mass: float | None = None,
    ) -> Robot: ...
    @property
    def name(self) -> str: ...
    @property
    def n_cables(self) -> int: ...
    @property
    def mass(self) -> float | None: ...
    @property
    def base(self) -> _F: ...
    @property
    def platform(self) -> _F: ...
    @property
    def pulley_axis(self) -> _F: ...
    @property
    def pulley_ref(self) -> _F: ...
    @property
    def pulley_radius(self) -> _F: ...
    @property
    def length_limits(self) -> _F: ...
    @property
    def workspace(self) -> tuple[list[float], list[float]] | None: ...
    def ik(self, pose: _F) -> _F: ...
    def ik_fast(self, poses: object) -> _F | None: ...
    def ik_batch(self, poses: _F) -> _F: ...
    def ik_details(self, pose: _F) -> dict[str, _F | bool]: ...
    def structure_matrix(self, pose: _F) -> _F: ...
    def fk(
        self,
        lengths: _F,
        guess: _F | None = None,
        max_iterations: int = 100,
        step_tolerance: float = 1e-12,
        max_residual: float = 1e-06,
    ) -> tuple[_F, int, float]: ...
    def limit_violation(self, lengths: _F) -> tuple[int, float] | None: ...

def matrix_from_euler(abc: _F) -> _F: ...
def euler_from_matrix(r: _F) -> _F: ...
def elementary(axis: int, angle: float) -> _F: ...
def quaternion_from_matrix(r: _F) -> _F: ...
def matrix_from_quaternion(q: _F) -> _F: ...
def log_rotation(r: _F) -> _F: ...
def exp_rotation(v: _F) -> _F: ...
def pose_error(r_og: _F, r_gp: _F, r_gp_star: _F, c: _F, c_star: _F) -> PoseError: ...
def equilibrium(
    robot: Robot,
    unstrained_m: _F,
    guess: _F,
    ea_n: float,
    weight_n_per_m: float,
    catenary: bool,
    mass_kg: float,
    com_m: tuple[float, float, float],
    gravity_m_s2: float = 9.81,
    frame_scale: float = 1.0,
    frame_centre_m: tuple[float, float, float] = ...,
    max_iterations: int = 60,
    tolerance_n: float = 1e-10,
) -> dict[str, object]: ...
def platform_wrench(
    robot: Robot,
    pose: _F,
    unstrained_m: _F,
    ea_n: float,
    weight_n_per_m: float,
    catenary: bool,
    mass_kg: float,
    com_m: tuple[float, float, float],
    gravity_m_s2: float = 9.81,
) -> tuple[list[float], _F]: ...
def catenary_span(
    span_m: float,
    rise_m: float,
    unstrained_m: float,
    ea_n: float,
    weight_n_per_m: float,
    wrapped_m: float = 0.0,
) -> tuple[float, float, float, float]: ...

@final
class Trajectory:
    def __new__(
        cls,
        robot: Robot,
        start: _F,
        end: _F,
        duration: float | None = None,
        limits: tuple[float, float, float, float, float, float] | None = None,
        min_duration: float = 0.2,
        cycle: float = 0.001,
        space: str = "operational",
    ) -> Self: ...
    @property
    def duration(self) -> float: ...
    @property
    def space(self) -> str: ...
    @property
    def start(self) -> _F: ...
    @property
    def end(self) -> _F: ...
    def profile(self, t: float) -> list[float]: ...
    def at(self, t: float, guess: _F | None = None) -> tuple[_F, _F, _F]: ...
    def check(self, dt: float) -> None: ...
    def sample(self, dt: float) -> dict[str, _F]: ...
    def sampler(self, dt: float) -> Sampler: ...

@final
class Sampler:
    def __iter__(self) -> Self: ...
    def __next__(self) -> tuple[float, _F]: ...
    def next_into(self, out: _F) -> float | None: ...
    @property
    def progress(self) -> tuple[int, int]: ...
    @property
    def dt(self) -> float: ...

def septic(tau: float) -> list[float]: ...

_V3 = tuple[float, float, float]
_Vec = _F | list[float] | tuple[float, ...]

@final
class Strategy:
    Paper: ClassVar[Strategy]
    Geodesic: ClassVar[Strategy]
    Jacobian: ClassVar[Strategy]
    @property
    def label(self) -> str: ...
    @staticmethod
    def variants() -> list[Strategy]: ...
    def __int__(self) -> int: ...

@final
class CorrectionParams:
    THRESHOLD_ANGLE_DEG: ClassVar[float]
    THRESHOLD_POSITION_MM: ClassVar[float]
    SATURATION_ANGLE_DEG: ClassVar[float]
    SATURATION_POSITION_MM: ClassVar[float]
    WEIGHT_NOISE_FLOOR: ClassVar[float]
    def __new__(
        cls,
        *,
        threshold_angle: float | None = None,
        threshold_position: float | None = None,
        saturation_angle: float | None = None,
        saturation_position: float | None = None,
        jacobian_scale: float | None = None,
        jacobian_radius: float | None = None,
        noise_floor: float | None = None,
    ) -> Self: ...
    @property
    def threshold_angle(self) -> float: ...
    @property
    def threshold_position(self) -> float: ...
    @property
    def saturation_angle(self) -> float: ...
    @property
    def saturation_position(self) -> float: ...
    @property
    def jacobian_scale(self) -> float: ...
    @property
    def jacobian_radius(self) -> float: ...
    @property
    def noise_floor(self) -> float: ...
    def noise_floor_si(self) -> tuple[float, float]: ...

@final
class PoseError:
    def __new__(cls, E: _F | list[list[float]], euler_et: _Vec, dc_o: _Vec) -> Self: ...
    @property
    def E(self) -> _F: ...
    @property
    def euler_et(self) -> _F: ...
    @property
    def dc_o(self) -> _F: ...

@final
class StepKind:
    Converged: ClassVar[StepKind]
    Rotate: ClassVar[StepKind]
    Translate: ClassVar[StepKind]
    Twist: ClassVar[StepKind]
    @property
    def label(self) -> str: ...
    @staticmethod
    def variants() -> list[StepKind]: ...
    def __int__(self) -> int: ...

@final
class Step:
    def __new__(
        cls,
        kind: StepKind,
        axis: int = 0,
        angle_rad: float = 0.0,
        delta_m: _Vec = ...,
        rotvec_rad: _Vec = ...,
    ) -> Self: ...
    @property
    def kind(self) -> StepKind: ...
    @property
    def axis(self) -> int: ...
    @property
    def angle_rad(self) -> float: ...
    @property
    def delta_m(self) -> _V3: ...
    @property
    def rotvec_rad(self) -> _V3: ...

def paper_step(err: PoseError, params: CorrectionParams) -> Step: ...
def geodesic_step(err: PoseError, params: CorrectionParams) -> Step: ...
def apply_step(commanded: _F, step: Step) -> _F: ...
def kabsch(observed: _F, commanded: _F, weights: _F | None = None) -> _F: ...

@final
class Broyden:
    def __new__(
        cls,
        lever: tuple[float, float, float] | list[float],
        params: CorrectionParams | None = None,
    ) -> Self: ...
    def step(
        self,
        err: PoseError,
        params: CorrectionParams,
        noise: tuple[float, float] | list[float] | None = None,
    ) -> Step: ...
    def cancel(self) -> None: ...
    @property
    def jacobian(self) -> _F: ...
    @property
    def lever(self) -> list[float]: ...
    @property
    def rog_error(self) -> _F: ...
    @property
    def radius(self) -> float: ...
    @property
    def updates(self) -> int: ...

@final
class RunStatus:
    Converged: ClassVar[RunStatus]
    MaxIterations: ClassVar[RunStatus]
    Stalled: ClassVar[RunStatus]
    Diverged: ClassVar[RunStatus]
    Timeout: ClassVar[RunStatus]
    PatternLost: ClassVar[RunStatus]
    Limits: ClassVar[RunStatus]
    Envelope: ClassVar[RunStatus]
    LinkLost: ClassVar[RunStatus]
    Interrupted: ClassVar[RunStatus]
    Error: ClassVar[RunStatus]
    Halted: ClassVar[RunStatus]
    DryRun: ClassVar[RunStatus]
    Declined: ClassVar[RunStatus]
    NotStill: ClassVar[RunStatus]
    @property
    def label(self) -> str: ...
    @property
    def converged(self) -> bool: ...
    @staticmethod
    def all() -> list[RunStatus]: ...
    @staticmethod
    def from_label(label: str) -> RunStatus: ...
    def __int__(self) -> int: ...
    def __hash__(self) -> int: ...

@final
class Incident:
    StopRequested: ClassVar[Incident]
    PatternLost: ClassVar[Incident]
    NotStill: ClassVar[Incident]
    PlanRefused: ClassVar[Incident]
    DryRunPlanned: ClassVar[Incident]
    Declined: ClassVar[Incident]
    LinkLost: ClassVar[Incident]
    Interrupted: ClassVar[Incident]
    Error: ClassVar[Incident]
    @property
    def status(self) -> RunStatus: ...
    def __int__(self) -> int: ...

@final
class EnvelopeBreach:
    @property
    def quantity(self) -> str: ...
    @property
    def distance(self) -> float: ...
    @property
    def limit(self) -> float: ...

@final
class Verdict:
    @property
    def status(self) -> RunStatus | None: ...
    @property
    def best(self) -> tuple[float, float] | None: ...
    @property
    def growing(self) -> int | None: ...

@final
class Supervisor:
    DIVERGENCE_FLOOR: ClassVar[float]
    def __new__(
        cls,
        *,
        max_iterations: int,
        divergence_iterations: int,
        stall_iterations: int,
        timeout_s: float = ...,
        max_total_correction_mm: float = ...,
        max_total_correction_deg: float = ...,
    ) -> Self: ...
    def timed_out(self, elapsed_s: float) -> bool: ...
    def on_incident(self, incident: Incident) -> RunStatus: ...
    def check_envelope(self, start: _F, pose: _F) -> EnvelopeBreach | None: ...
    def decide(
        self, iteration: int, step: Step, orientation: float, position: float
    ) -> Verdict: ...
    @property
    def growing(self) -> int: ...
    @property
    def best(self) -> tuple[float, float]: ...

#: Whether this build decodes rectangles of JPEGs (built against the system's libjpeg-turbo).
JPEG_REGION_DECODE: bool

def decode_gray_region(
    jpeg: bytes, rect: tuple[int, int, int, int]
) -> tuple[NDArray[np.uint8], tuple[int, int, int, int], tuple[int, int]]: ...
