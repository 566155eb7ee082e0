"""Open a cell for work: its controller, its camera and its clock, from the cell config.

``controller = "sim"``: the simulated cell in process (virtual clock with ``fast``), the true
platform placed at the target pose of ``[sim]`` for recording and, for referencing, perturbed as
in the demos. ``controller = "ads"``: the ADS bridge to the PLC named in ``[ads]`` and the camera
of ``camera.source`` (an MJPEG URL, a device, a folder), on the wall clock.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref.app.cell import CellConfig
from cableref.base.arrays import F64
from cableref.base.clock import Clock, RealClock, VirtualClock
from cableref.base.errors import ConfigError, PlcError
from cableref.camera import open_source
from cableref.camera.base import FrameSource
from cableref.plc import AdsController, PlcErrorId, State
from cableref.procedure.controller import Controller, move_to
from cableref.procedure.rig import Rig
from cableref.robot.rotation import euler_from_matrix, matrix_from_euler
from cableref.robot.trajectory import MotionLimits
from cableref.sim.cell import SimCell
from cableref.vision import PoseSource, make_sensor


@dataclass
class CellRuntime:
    """What the procedure runs on."""

    config: CellConfig
    controller: Controller
    source: FrameSource
    clock: Clock
    sensor: PoseSource
    #: The R_og the procedure works with (the cell's, or the simulator's given one).
    R_og: F64
    sim: SimCell | None = None  # the SimCell when simulated: its ground truth
    closers: list[Callable[[], None]] = field(default_factory=list)

    @property
    def rig(self) -> Rig:
        """What the procedure's entry points are given: this cell's controller, camera, pose
        sensor and clock, with its ``[procedure]``, ``[limits]``, mounting and camera latency."""
        cfg = self.config
        return Rig(
            self.controller,
            self.source,
            self.sensor,
            self.clock,
            proc=cfg.procedure,
            limits=cfg.limits,
            mounting=cfg.mounting,
            camera_latency_s=cfg.camera_latency_s,
        )

    def close(self) -> None:
        while self.closers:
            try:
                self.closers.pop()()
            except Exception:  # noqa: BLE001 (closing must go on)
                pass

    def __enter__(self) -> CellRuntime:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def paper_like_drift(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A home drift like eq. 16's eps_b (mean +- std of the paper's trials), mm and deg."""
    mm = rng.normal([0.445, -1.195, -9.89], [1.79, 0.45, 3.0])
    deg = rng.normal([-0.2021, 0.1304, 0.3084], [0.2988, 0.1169, 0.349])
    return mm, deg


def arrival_offset(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """About 10 mm and 1 deg off, in random directions (the platform "in the neighbourhood")."""
    d = rng.normal(size=3)
    a = rng.normal(size=3)
    return 10.0 * d / np.linalg.norm(d), 1.0 * a / np.linalg.norm(a)


def perturb(
    drift: Callable[[Any, Any], None],
    controller: Controller,
    mounting: str,
    d_mm: ArrayLike,
    d_deg: ArrayLike,
    limits: MotionLimits,
) -> None:
    """Homing (camera fixed): the home drifts under a constant command (``drift(m, rad)``).
    Facade (camera on the platform): the platform is commanded to a pose ``d_mm``, ``d_deg`` off
    the recorded one."""
    d_mm = np.asarray(d_mm, dtype=np.float64)
    d_deg = np.asarray(d_deg, dtype=np.float64)
    if mounting == "camera_fixed":
        drift(d_mm / 1000.0, np.radians(d_deg))
        return
    cmd = controller.commanded_pose()
    R = matrix_from_euler(np.radians(d_deg)) @ matrix_from_euler(cmd[3:])
    move_to(controller, np.r_[cmd[:3] + d_mm / 1000.0, euler_from_matrix(R)], limits=limits)


def default_perturbation(cfg: CellConfig) -> tuple[np.ndarray, np.ndarray]:
    """``[sim] drift_mm / drift_deg`` where given, else drawn from the seed like the demos."""
    rng = np.random.default_rng(cfg.sim.seed + 1000)
    d_mm, d_deg = paper_like_drift(rng) if cfg.mounting == "camera_fixed" else arrival_offset(rng)
    if cfg.sim.drift_mm is not None:
        d_mm = np.asarray(cfg.sim.drift_mm, dtype=np.float64)
    if cfg.sim.drift_deg is not None:
        d_deg = np.asarray(cfg.sim.drift_deg, dtype=np.float64)
    return d_mm, d_deg


def open_cell(cfg: CellConfig, *, fast: bool = True, perturbed: bool = False) -> CellRuntime:
    """Build the runtime of a cell; with the simulator, ``perturbed`` applies its perturbation."""
    sensor = make_sensor(cfg.camera, cfg.pattern)
    if cfg.controller == "sim":
        if cfg.camera_source != "sim":
            # the simulated robot renders its own camera: a real one would be silently unused
            raise ConfigError(
                f"camera.source: {cfg.camera_source!r} needs controller = 'ads' (a simulated "
                "robot renders its own camera: source = 'sim'); set one or the other"
            )
        clock: Clock = VirtualClock() if fast else RealClock()
        sim = SimCell(cfg, clock)
        sim.place_true(np.r_[cfg.sim.target_position_m, np.radians(cfg.sim.target_orientation_deg)])
        clock.sleep(cfg.procedure.settle_s)
        if perturbed:
            perturb(sim.drift, sim.controller, cfg.mounting, *default_perturbation(cfg), cfg.limits)
            clock.sleep(cfg.procedure.settle_s)
        return CellRuntime(
            cfg, sim.controller, sim.camera, clock, sensor, sim=sim, R_og=sim.R_og_given
        )
    # controller = "ads": real I/O, wall clock
    if cfg.camera_source == "sim":
        raise ConfigError(
            "camera.source: 'sim' needs controller = 'sim'; with controller = 'ads' give the "
            "camera's MJPEG URL (e.g. the one `cableref sim serve --cell` prints)"
        )
    controller = connect_plc(cfg)
    try:
        refuse_plc_in_error(controller, cfg)
        source = open_source(cfg.camera_source)
    except BaseException:
        controller.close()
        raise
    rt = CellRuntime(cfg, controller, source, RealClock(), sensor, R_og=cfg.R_og)
    rt.closers.append(controller.close)
    rt.closers.append(rt.source.close)
    return rt


def connect_plc(cfg: CellConfig, *, claim: bool = True) -> AdsController:
    """The ADS bridge to the PLC of the cell's ``[ads]`` table (``controller = "ads"``).

    It claims the PLC (a PLC that another live client holds refuses it, naming that client);
    ``claim=False`` opens an observer that only reads the status (``cableref plc status``)."""
    if cfg.controller != "ads":
        raise ConfigError(
            f"controller: {cfg.controller!r} in {cfg.path}: the PLC commands need a cell with "
            'controller = "ads" and an [ads] table'
        )
    return AdsController.connect(cfg.robot, cfg.ads, claim=claim)


def plc_error_text(error_id: int) -> str:
    """A PLC error id by its name (``HEARTBEAT_LOST (2)``)."""
    try:
        return f"{PlcErrorId(error_id).name} ({error_id})"
    except ValueError:
        return f"unknown ({error_id})"


def refuse_plc_in_error(controller: AdsController, cfg: CellConfig) -> None:
    """A PLC left in ERROR (by a heartbeat loss, a rejected command) refuses every move until
    it is reset, and one that does not know its pose (a streamed move stopped part-way) every
    move that starts from it: say so before anything is measured, with the command that
    recovers it."""
    st = controller.status()
    if st.state == State.ERROR:
        raise PlcError(
            f"the PLC at {controller.address} is in ERROR ({plc_error_text(st.error_id)}, "
            f"command seq {st.error_seq}): check the cell, then clear it with "
            f"`cableref plc reset --cell {cfg.path}`"
        )
    if not st.pose_valid:
        raise PlcError(
            f"the PLC at {controller.address} does not know its pose (a streamed move was "
            "stopped part-way): re-reference it from its cable set-points with "
            f"`cableref plc reset --cell {cfg.path}`"
        )
