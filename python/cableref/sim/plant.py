"""The physical plant of the simulated cell (``[sim] plant = "elastic" | "catenary"``): the true
platform rests where its weight and the forces of elastic (or sagging) cables balance, the winches
deliver their lengths through a friction band, the fibre creeps, the frame expands, and after a
move the platform rings in the modes of its stiffness (docs/DESIGN.md, "The physical plant").

The controller still commands lengths from the nominal (rigid) model, as one that ignores
elasticity and sag would. The plant has :class:`~cableref.sim.cell.TruePlant`'s interface.

IPAnema 3 defaults (``SimConfig``) and where they come from:

- cables: IPAnema 3 runs synthetic fibre (HMPE, Dyneema) cables (Pott, *Cable-Driven Parallel
  Robots: Theory and Application*, Springer STAR 120, 2018; Miermeister, Kraus, Pott, "An
  elastic cable model for cable-driven parallel robots including hysteresis effects", CableCon
  2015, Mechanisms and Machine Science 32, pp. 17-28, which measures IPAnema's cables' hysteresis).
  The cable's diameter and modulus are not given in the sources at hand, so these are
  **assumed**, not published IPAnema 3 figures: a 4 mm HMPE braid, ``cable_ea_n = 2.4e5`` N (an
  effective 19 GPa on the nominal section), ``cable_weight_n_per_m = 0.095`` (12.6 mm^2 of HMPE
  at a fill factor of 0.8; HMPE's specific gravity is about 0.95-0.97, e.g. nauCAT, "Which rope
  and why", 2018).
- ``platform_mass_kg = 30``: the robot file's ``[platform] mass`` (cdpyr's IPAnema 3 sample
  has no mass; 30 kg is the file's figure); ``platform_inertia_kg_m2 = (6.3, 0.8, 5.7)``: a
  uniform box of 30 kg over the platform anchors' extent (0.2 x 1.5 x 0.52 m), **assumed**.
- ``cable_pretension_n = 400``: **assumed** (the sources give no pretension; it keeps every
  cable of the IPAnema 3 frame taut across the default workspace with the 3 mm anchor and 2 mm
  length errors).
- hysteresis, creep and thermal drift: off by default; ``frame_expansion_per_k = 1.2e-5``
  (structural steel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cableref.base.arrays import F64, pose6
from cableref.base.clock import Clock
from cableref.robot import Robot
from cableref.robot.rotation import euler_from_matrix, exp, log, matrix_from_euler
from cableref.robot.trajectory import Trajectory
from cableref.sim.config import SimConfig
from cableref.sim.statics import CableModel, Statics, equilibrium, mass_matrix, modes

#: Below this envelope (m or rad) the ringing is exactly zero (a settled pose renders from the
#: camera's cache again).
RING_FLOOR = 1e-7

#: Sampling of a move for its modal response (s).
RING_DT_S = 0.002


def _parallel_axis(mass: float, d: F64) -> F64:
    """The diagonal of the parallel-axis term of a mass at offset ``d``."""
    return np.asarray(mass * (np.dot(d, d) - d**2), dtype=np.float64)


def cable_model(cfg: SimConfig) -> CableModel:
    """The cables and load of ``[sim]``: the platform and the payload as one rigid body."""
    m_p, m_l = cfg.platform_mass_kg, cfg.payload_mass_kg
    c_p = np.asarray(cfg.platform_com_m, dtype=np.float64)
    c_l = np.asarray(cfg.payload_position_m, dtype=np.float64)
    m = m_p + m_l
    com = (m_p * c_p + m_l * c_l) / m
    # the payload is a point mass; the platform's inertia moves to the common centre
    i_p = np.asarray(cfg.platform_inertia_kg_m2, dtype=np.float64)
    inertia = i_p + _parallel_axis(m_p, c_p - com) + _parallel_axis(m_l, c_l - com)
    return CableModel(
        ea_n=cfg.cable_ea_n,
        weight_n_per_m=cfg.cable_weight_n_per_m,
        catenary=cfg.plant == "catenary",
        mass_kg=m,
        com_m=(float(com[0]), float(com[1]), float(com[2])),
        inertia_kg_m2=(float(inertia[0]), float(inertia[1]), float(inertia[2])),
    )


class Play:
    """The friction band of the winches: per cable a play operator of half-width ``band_m``;
    the delivered length follows the commanded one only once it is more than the band away, so
    it lags by up to the band on the side it last came from."""

    def __init__(self, band_m: F64, offset: F64) -> None:
        self.band = np.asarray(band_m, dtype=np.float64)
        self._lag = np.asarray(offset, dtype=np.float64)  # delivered - commanded, within the band
        self.delivered: F64 | None = None

    def peek(self, commanded: F64) -> F64:
        if self.delivered is None:
            return commanded + self._lag
        return np.clip(self.delivered, commanded - self.band, commanded + self.band)

    def apply(self, commanded: F64) -> F64:
        self.delivered = self.peek(commanded)
        return self.delivered


@dataclass(frozen=True)
class Ringing:
    """The platform's free vibration after a move: ``e(t) = Phi q(t)`` with each modal
    coordinate a damped oscillation from ``(q0, qd0)`` (in the stiffness matrix's coordinates:
    translation of P and rotation vector, H_O)."""

    shapes: F64  # (6, n) mass-normalised mode shapes
    omega: F64  # (n,) undamped angular frequencies (rad/s)
    zeta: float
    q0: F64
    qd0: F64

    def offset(self, dt: float) -> F64 | None:
        """The deviation from the rest pose ``dt`` after the move's end (None: below the floor)."""
        if dt < 0:
            return None
        s = self.zeta * self.omega
        wd = self.omega * math.sqrt(1.0 - self.zeta**2)
        env = np.exp(-s * dt)
        amp = np.hypot(self.q0, (self.qd0 + s * self.q0) / wd) * env
        if float(np.abs(self.shapes).max(axis=0) @ amp) < RING_FLOOR:
            return None
        q = env * (self.q0 * np.cos(wd * dt) + (self.qd0 + s * self.q0) / wd * np.sin(wd * dt))
        return np.asarray(self.shapes @ q, dtype=np.float64)


def displaced(pose: F64, e: F64) -> F64:
    """``pose`` moved by ``e`` (translation of P, rotation vector on the left, H_O)."""
    R = exp(e[3:]) @ matrix_from_euler(pose[3:])
    return np.asarray(np.r_[pose[:3] + e[:3], euler_from_matrix(R)], dtype=np.float64)


class PhysicalPlant:
    """Where the platform really rests for commanded cable lengths, on elastic or sagging
    cables (:mod:`cableref.sim.statics`).

    The unstrained length of cable i is ``d_i / (1 + pretension / EA) + offset_i + creep_i``,
    where ``d_i`` is the length the winch delivers for the commanded ``l_i`` (through the friction
    band, :class:`Play`). Each solve starts from the last rest pose.
    """

    def __init__(
        self,
        true_robot: Robot,
        offsets_m: ArrayLike,
        pose: ArrayLike,
        cfg: SimConfig,
        clock: Clock,
    ) -> None:
        m = true_robot.n_cables
        self.robot = true_robot
        self.offsets = np.array(offsets_m, dtype=np.float64)
        self.model = cable_model(cfg)
        self.kappa = 1.0 / (1.0 + cfg.cable_pretension_n / cfg.cable_ea_n)
        self.pose = pose6(pose).copy()
        self.lengths = np.zeros(m)
        self.cycles = 0
        self.zeta = cfg.vibration_damping_ratio
        self.clock = clock
        self._t0 = self._t_last = clock.now()
        # seeded from a generator of its own: the cell's draws (anchors, offsets) stay as they are
        r = np.random.default_rng([int(cfg.seed), 26])
        band = cfg.hysteresis_mm / 1000.0 * r.uniform(0.5, 1.0, m)
        self.play = Play(band, band * r.uniform(-1.0, 1.0, m)) if cfg.hysteresis_mm > 0 else None
        self.creep_rate = cfg.creep_per_h_per_kn * np.exp(r.normal(0.0, 0.3, m))
        self.creep = np.zeros(m)
        self.thermal_k_per_h = cfg.thermal_drift_k_per_h * (1.0 + 0.25 * r.normal())
        self.expansion = cfg.frame_expansion_per_k
        self.frame_centre = true_robot.base.mean(axis=0)
        self.last: Statics | None = None

    # -- the state -------------------------------------------------------------------------
    def unstrained(self, delivered: F64) -> F64:
        return np.asarray(delivered * self.kappa + self.offsets + self.creep, dtype=np.float64)

    def frame_scale(self) -> float:
        dT = self.thermal_k_per_h * (self.clock.now() - self._t0) / 3600.0
        return 1.0 + self.expansion * dT

    def _advance(self) -> None:
        """Creep over the time since the last command, under the last tensions."""
        now = self.clock.now()
        dt_h = (now - self._t_last) / 3600.0
        self._t_last = now
        if dt_h > 0 and self.last is not None and self.creep_rate.any():
            t_kn = 0.5 * (self.last.tension_platform_n + self.last.tension_pulley_n) / 1000.0
            self.creep += self.last.length_m * self.creep_rate * t_kn * dt_h

    def solve(self, lengths: ArrayLike, guess: ArrayLike | None = None) -> Statics:
        """The equilibrium for commanded ``lengths`` (the friction band's state unchanged)."""
        cmd = np.asarray(lengths, dtype=np.float64)
        d = cmd if self.play is None else self.play.peek(cmd)
        return equilibrium(
            self.robot,
            self.unstrained(d),
            self.pose if guess is None else guess,
            self.model,
            frame_scale=self.frame_scale(),
            frame_centre_m=self.frame_centre,
        )

    # -- TruePlant's interface ---------------------------------------------------------------
    def pose_for(self, lengths: ArrayLike, guess: ArrayLike | None = None) -> F64:
        return self.solve(lengths, guess).pose

    def command_lengths(self, lengths: ArrayLike) -> None:
        """One controller cycle: the winches deliver ``lengths``; the platform comes to rest."""
        self._advance()
        self.lengths = np.array(lengths, dtype=np.float64)
        if self.play is not None:
            self.play.apply(self.lengths)
        st = self.solve(self.lengths)
        self.last = st
        self.pose = st.pose.copy()
        self.cycles += 1

    def actual_lengths(self) -> F64:
        return self.lengths.copy()

    @property
    def slack_cables(self) -> list[int]:
        return [] if self.last is None else self.last.slack_cables

    # -- the platform's own vibration -------------------------------------------------------
    def ringing(self, trajectory: Trajectory) -> Ringing | None:
        """The free vibration left after ``trajectory``: the modes of the stiffness at the rest
        pose, each driven during the move by the platform's inertia (``-Phi^T M a`` with ``a``
        the commanded acceleration, Duhamel's integral of the damped impulse response)."""
        if self.last is None or self.model.mass_kg <= 0:
            return None
        M = mass_matrix(self.pose, self.model)
        omega, shapes = modes(self.last.stiffness, M)
        s = trajectory.sample(RING_DT_S)
        if len(s.t) < 3:
            return None
        R_end = matrix_from_euler(s.poses[-1, 3:])
        rot = np.array([log(matrix_from_euler(p[3:]) @ R_end.T) for p in s.poses])
        x = np.c_[s.poses[:, :3], rot]
        acc = np.zeros_like(x)
        acc[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) / RING_DT_S**2
        f = -(acc @ M) @ shapes  # (N, n) modal forces
        tau = (s.t[-1] - s.t)[:, None]
        sig = self.zeta * omega
        wd = omega * math.sqrt(1.0 - self.zeta**2)
        env = np.exp(-sig * tau)
        h = env * np.sin(wd * tau) / wd
        hd = env * (np.cos(wd * tau) - sig / wd * np.sin(wd * tau))
        q0 = (f * h).sum(axis=0) * RING_DT_S
        qd0 = (f * hd).sum(axis=0) * RING_DT_S
        return Ringing(shapes=shapes, omega=omega, zeta=self.zeta, q0=q0, qd0=qd0)


__all__ = ["PhysicalPlant", "Play", "Ringing", "cable_model", "displaced"]
