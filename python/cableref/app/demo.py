"""The demos: the whole procedure on the simulated cell, judged against its ground truth.

``homing``: camera on the ground, pattern on the platform; the home drifts like the paper's
``eps_b`` (millimetres in x and y, about 10 mm in z, tenths of a degree) and is restored.
``facade``: camera on the platform, pattern on a bracket; the platform arrives about 10 mm and
1 deg off the recorded pose and is brought back.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref.app.cell import CellConfig, default_cell, load_cell
from cableref.app.runtime import CellRuntime, default_perturbation, perturb
from cableref.app.workflow import RunWatcher, check_dry_run, referencing_run
from cableref.base.checks import checked
from cableref.base.clock import RealClock, VirtualClock
from cableref.base.errors import InputError
from cableref.camera.base import FrameSource
from cableref.procedure.controller import Controller
from cableref.procedure.log import Event
from cableref.procedure.records import DemoRecord, PerturbedRecord, TargetRecord
from cableref.procedure.rog import RogEstimate
from cableref.procedure.run import Confirm, Progress, halting_on_error, record_target
from cableref.procedure.targets import TargetStore
from cableref.robot.rotation import angle_between, matrix_from_euler
from cableref.sim.cell import SimCell, pose_difference
from cableref.sim.config import SimConfig
from cableref.sim.network import serve_cell
from cableref.vision import Pattern, PoseSource, make_sensor

SCENARIOS = ("homing", "facade")

#: The camera and pose sensor of a simulated cell, instead of its rendered frames and the
#: pattern's sensor (``run_demo(..., sensing=)``).
Sensing = Callable[[SimCell], tuple[FrameSource, PoseSource]]


def error_entry(x: ArrayLike, x_ref: ArrayLike) -> dict[str, list[float]]:
    dp, de = pose_difference(x, x_ref)
    return {"position_mm": (dp * 1000).tolist(), "orientation_deg": np.degrees(de).tolist()}


@dataclass(frozen=True)
class DemoOptions:
    """What a demo run is asked for (``cableref demo homing|facade``'s options); checked when
    built. None keeps the cell's value.

    ``scenario``: ``homing`` or ``facade``. ``cell_file``: the cell (default: the scenario's
    built-in one). ``seed``, ``drift_mm``, ``drift_deg``, ``rog_error_deg``,
    ``capture_stamps``, ``occlusion_fraction``: over the cell's ``[sim]`` (``capture_stamps``
    False makes the simulated camera withhold its capture stamps; ``occlusion_fraction`` hides
    that fraction of the board the whole run). ``fast``: the virtual clock (not with
    ``network``). ``out``: the run directory (default under the cell's ``data_dir/runs``).

    ``estimate_rog``: before the procedure, estimate R_og from probe moves
    (:func:`cableref.procedure.rog.estimate_rog`) and use it instead of the configured one; the
    summary then reports ``rog_estimate_error_deg`` (against the simulator's truth) and
    ``rog_estimate_spread_deg``.

    ``strategy``, ``quick_measure``, ``settle``: as the command line's ``--strategy``,
    ``--quick-measure`` and ``--settle`` (:meth:`~cableref.app.cell.CellConfig.with_procedure`).

    ``camera_preset``: ``"default"`` or ``"paper"`` instead of the cell's ``[sim] camera``
    (:mod:`cableref.sim.camera_presets`: the paper's wireless camera, with vibration).

    ``network``: serve the simulated cell over ADS and MJPEG on loopback
    (:mod:`cableref.sim.network`) and run the same procedure through an ``AdsController``
    (``ads_mode`` ``"pose"`` or ``"cables"``) and an ``MjpegSource``, on the wall clock.

    ``dry_run``: the procedure plans and checks its first correction and sends nothing (status
    ``dry_run``; the summary's ``planned``); it cannot go with ``estimate_rog``, which moves.

    ``pattern``: a pattern spec instead of the cell's, e.g. ``"scene"`` (the simulated cell then
    shows a textured plane where the board was, and the scene sensor references against it) or
    a ChArUco board or an AprilTag grid; a board is placed with its centre where the cell's
    board had its centre.
    """

    scenario: str
    cell_file: Path | None = None
    seed: int | None = None
    fast: bool = True
    strategy: str | None = None
    drift_mm: tuple[float, float, float] | None = None
    drift_deg: tuple[float, float, float] | None = None
    rog_error_deg: tuple[float, float, float] | None = None
    out: Path | None = None
    network: bool = False
    ads_mode: str = "pose"
    estimate_rog: bool = False
    quick_measure: bool = False
    camera_preset: str | None = None
    dry_run: bool = False
    settle: str | None = None
    capture_stamps: bool | None = None
    pattern: str | None = None
    occlusion_fraction: float | None = None

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise InputError(
                f"scenario must be one of {', '.join(SCENARIOS)}, got {self.scenario!r}"
            )
        check_dry_run(self.dry_run, self.estimate_rog)
        if self.ads_mode not in ("pose", "cables"):
            raise InputError(f"--ads-mode: must be pose or cables, got {self.ads_mode!r}")
        for name, (flag, most, unit) in _PERTURBATION_BOUNDS.items():
            v = getattr(self, name)
            if v is not None and not all(abs(x) <= most for x in v):  # nan fails too
                raise InputError(f"{flag}: each component within +-{most:g} {unit}, got {list(v)}")
        for name in ("cell_file", "out"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, Path(v))
        for name, key in _SIM_OPTIONS.items():  # checked by [sim]'s own rules and bounds
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, checked(SimConfig, name, v, key))

    def sim_overrides(self) -> dict[str, Any]:
        """The options that go into the cell's ``[sim]`` (those given)."""
        return {k: getattr(self, k) for k in _SIM_OPTIONS if getattr(self, k) is not None}


#: The demo's perturbations, bounded: a drift is millimetres (the envelope stops a run at 50 mm
#: by default), an angle at most half a turn; 1e308 mm is finite but no pose's.
_PERTURBATION_BOUNDS = {
    "drift_mm": ("--drift-mm", 1000.0, "mm"),
    "drift_deg": ("--drift-deg", 180.0, "deg"),
    "rog_error_deg": ("--rog-error-deg", 180.0, "deg"),
}
#: The options over the cell's ``[sim]``, by the name an error gives them (the CLI's).
_SIM_OPTIONS = {
    "seed": "--seed",
    "rog_error_deg": "--rog-error-deg",
    "drift_mm": "--drift-mm",
    "drift_deg": "--drift-deg",
    "capture_stamps": "capture_stamps",
    "occlusion_fraction": "--occlusion",
}


def _with_pattern(cfg: CellConfig, pattern: Pattern) -> CellConfig:
    """The cell with another pattern, a board centred where the cell's board was (a grid of tags
    has its origin at a corner, a chessboard at its first inner corner)."""
    old = cfg.pattern
    if pattern.kind == "scene" or old.kind == "scene":
        return cfg.with_overrides(pattern=pattern)
    shift = np.array([*old.centre, 0.0]) - np.array([*pattern.centre, 0.0])
    s = cfg.sim
    if cfg.mounting == "camera_fixed":  # the pattern is P', on the platform
        R = matrix_from_euler(np.radians(s.platform_part_orientation_deg))
        p = np.asarray(s.platform_part_position_m, dtype=np.float64) + R @ shift
        sim = replace(s, platform_part_position_m=(float(p[0]), float(p[1]), float(p[2])))
    else:  # the pattern is G, on the ground
        R = matrix_from_euler(np.radians(cfg.r_og_deg))
        g = np.asarray(s.ground_part_position_m, dtype=np.float64) + R @ shift
        sim = replace(s, ground_part_position_m=(float(g[0]), float(g[1]), float(g[2])))
    return cfg.with_overrides(pattern=pattern, sim=sim)


def run_demo(
    options: DemoOptions,
    *,
    progress: Progress | None = None,
    watcher: RunWatcher | None = None,
    confirm: Confirm | None = None,
    report: bool = True,
    sensing: Sensing | None = None,
) -> dict[str, Any]:
    """Run one demo as ``options`` say; returns the JSON object the CLI prints (the run's
    :meth:`~cableref.app.workflow.ReferencingRun.summary` with the demo's fields).

    ``progress`` sees every measurement and the end (the CLI's lines). ``watcher`` (the live view
    of :mod:`cableref.ui`): attached once the cell is perturbed, before the procedure; its stop
    request ends the run with status ``halted``. ``confirm``: asked before every move of the
    procedure, False ends it with status ``declined``. ``report``: False writes no report (the
    log only). ``sensing``: the camera and pose sensor instead of the simulated camera's frames
    and the pattern's sensor (a study's surrogate sensor, :mod:`cableref.app.study.surrogate`).
    """
    o = options
    scenario = o.scenario
    cfg = load_cell(
        o.cell_file if o.cell_file is not None else default_cell(scenario),
        camera_preset=o.camera_preset,
    )
    sim = replace(cfg.sim, **o.sim_overrides())
    cfg = cfg.with_overrides(sim=sim).with_procedure(
        strategy=o.strategy, quick_measure=o.quick_measure, settle=o.settle
    )
    if o.pattern is not None:
        cfg = _with_pattern(cfg, Pattern.parse(o.pattern))
    clock = VirtualClock() if o.fast and not o.network else RealClock()
    cell = SimCell(cfg, clock)

    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%f")
    run_dir = (
        o.out if o.out is not None else cfg.data_dir / "runs" / f"{stamp}-{scenario}-s{sim.seed}"
    )
    store = TargetStore(run_dir / "targets")
    sensor = make_sensor(cfg.camera, cfg.pattern)

    with referencing_run(run_dir, clock, report=report) as run, contextlib.ExitStack() as stack:
        log = run.log
        log.write(
            DemoRecord(scenario=scenario, seed=int(sim.seed), cell=str(cfg.path), fast=o.fast)
        )
        # 1. The manual installation: the true platform exactly at the target, then record.
        target_pose = np.r_[sim.target_position_m, np.radians(sim.target_orientation_deg)]
        cell.place_true(target_pose)
        controller: Controller = cell.controller
        camera: FrameSource = cell.camera
        if sensing is not None:
            camera, sensor = sensing(cell)
        drift = cell.drift
        if o.network:
            net = stack.enter_context(serve_cell(cell))
            controller, camera = net.connect(mode=o.ads_mode)
            stack.callback(controller.close)
            stack.callback(camera.close)
            drift = net.drift  # under the plant's lock (the PLC cycle runs in a thread)
            log.write(Event.NETWORK, **net.info(), ads_mode=o.ads_mode)
        elif not clock.virtual:
            # The first frame renders the pattern's texture (seconds on a loaded machine): on the
            # wall clock it would eat the first measurement window (serve_cell waits likewise).
            camera.latest(timeout=60.0)
        clock.sleep(cfg.procedure.settle_s)
        # The configured R_og is off the truth by [sim] rog_error_deg.
        rt = CellRuntime(cfg, controller, camera, clock, sensor, sim=cell, R_og=cell.R_og_given)
        run.controller, run.phase = controller, "recording"  # a scene's probe move moves
        target = record_target(
            "home" if scenario == "homing" else "bracket", rt.rig, cell=str(cfg.path)
        )
        store.save(target, force=True)  # a reused --out: this demo's own target
        truth = cell.truth.target_pose
        log.write(
            TargetRecord(name=target.name, c_m=tuple(target.c_m), true_pose=tuple(truth.tolist()))
        )

        # 2. The perturbation (drawn from the seed, or as given).
        d_mm, d_deg = default_perturbation(cfg)
        with halting_on_error(controller, log, clock=clock, phase="perturbation"):
            perturb(drift, controller, cfg.mounting, d_mm, d_deg, cfg.limits)
            clock.sleep(cfg.procedure.settle_s)
        before = error_entry(cell.true_pose, truth)
        log.write(
            PerturbedRecord(
                drift_mm=tuple(float(v) for v in d_mm),
                drift_deg=tuple(float(v) for v in d_deg),
                true_pose=tuple(cell.true_pose.tolist()),
                error_before=before,
            )
        )

        run.phase = "referencing"
        if watcher is not None:
            rt = watcher.attach(rt, target, log)
            run.controller = rt.controller

        # 2b. Optionally, R_og from probe moves instead of the configured (laser tracker) one.
        rog_estimate: dict[str, float] = {}
        if o.estimate_rog:

            def against_truth(est: RogEstimate) -> dict[str, float]:
                err = math.degrees(angle_between(est.R_og, cell.T_OG[:3, :3]))
                rog_estimate.update(
                    rog_estimate_error_deg=err, rog_estimate_spread_deg=est.spread_deg
                )
                return rog_estimate

            run.estimate_rog(rt, against_truth)

        # 3. The procedure.
        t_run = clock.now()
        run.reference(
            rt,
            target,
            progress=progress,
            stop=watcher.stop if watcher is not None else None,
            dry_run=o.dry_run,
            confirm=confirm,
        )
        demo = {
            "scenario": scenario,
            "strategy": cfg.procedure.strategy,
            "sim_time_s": clock.now() - t_run,
            "seed": sim.seed,
            "camera_preset": sim.camera,
            "settle_mode": cfg.procedure.settle_mode,
            "capture_stamps": sim.capture_stamps,
            "pattern": cfg.pattern.canonical_spec,
            "error_before": before,
            "error_after": error_entry(cell.true_pose, truth),
            "rog_error_deg": list(sim.rog_error_deg),
            **rog_estimate,
        }
        log.write(Event.SUMMARY, **run.summary(**demo))
    return run.summary(**demo)


def eq16_norms(entry: dict[str, list[float]]) -> tuple[float, float]:
    """Position error norm (mm) and largest angle (deg) of an error entry."""
    return float(np.linalg.norm(entry["position_mm"])), float(
        max(abs(v) for v in entry["orientation_deg"])
    )


__all__ = ["SCENARIOS", "DemoOptions", "Sensing", "eq16_norms", "run_demo"]
