"""The demos: the whole procedure on the simulated cell, judged against its ground truth.

``homing``: camera on the ground, pattern on the platform; the home drifts like the paper's
``eps_b`` (millimetres in x and y, about 10 mm in z, tenths of a degree) and is restored.
``facade``: camera on the platform, pattern on a bracket; the platform arrives about 10 mm and
1 deg off the recorded pose and is brought back.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref.app.cell import default_cell, load_cell
from cableref.app.runtime import CellRuntime, default_perturbation, perturb
from cableref.app.workflow import RunWatcher, referencing_run
from cableref.base.clock import RealClock, VirtualClock
from cableref.base.errors import InputError
from cableref.camera.base import FrameSource
from cableref.procedure.controller import Controller
from cableref.procedure.log import Event
from cableref.procedure.rog import RogEstimate
from cableref.procedure.run import Confirm, Progress, halting_on_error, record_target
from cableref.procedure.targets import TargetStore
from cableref.robot.rotation import angle_between
from cableref.sim.cell import SimCell, pose_difference
from cableref.sim.network import serve_cell
from cableref.vision import Pattern, make_sensor

SCENARIOS = ("homing", "facade")


def error_entry(x: ArrayLike, x_ref: ArrayLike) -> dict[str, list[float]]:
    dp, de = pose_difference(x, x_ref)
    return {"position_mm": (dp * 1000).tolist(), "orientation_deg": np.degrees(de).tolist()}


def run_demo(
    scenario: str,
    *,
    cell_file: str | Path | None = None,
    seed: int | None = None,
    fast: bool = True,
    strategy: str | None = None,
    drift_mm: Sequence[float] | None = None,
    drift_deg: Sequence[float] | None = None,
    rog_error_deg: Sequence[float] | None = None,
    out: str | Path | None = None,
    progress: Progress | None = None,
    network: bool = False,
    ads_mode: str = "pose",
    estimate_rog: bool = False,
    quick_measure: bool = False,
    camera_preset: str | None = None,
    watcher: RunWatcher | None = None,
    dry_run: bool = False,
    confirm: Confirm | None = None,
    settle: str | None = None,
    capture_stamps: bool | None = None,
    pattern: str | None = None,
    occlusion_fraction: float | None = None,
) -> dict[str, Any]:
    """Run one demo; returns the JSON object the CLI prints.

    ``estimate_rog``: before the procedure, estimate R_og from probe moves
    (:func:`cableref.procedure.rog.estimate_rog`) and use it instead of the configured one; the
    summary then reports ``rog_estimate_error_deg`` (against the simulator's truth) and
    ``rog_estimate_spread_deg``.

    ``quick_measure``: skip stale frames by their capture stamps instead of a fixed settle, and
    end each measurement window once the standard error is a quarter of the thresholds.
    ``settle``: the settle mode (``fixed``, ``timestamps``, ``still``) over the cell's and
    quick_measure's. ``capture_stamps``: False makes the simulated camera withhold its capture
    stamps (``[sim] capture_stamps = false``); None keeps the cell's.

    ``camera_preset``: ``"default"`` or ``"paper"`` instead of the cell's ``[sim] camera``
    (:mod:`cableref.sim.camera_presets`: the paper's wireless camera, with vibration).

    ``network``: serve the simulated cell over ADS and MJPEG on loopback
    (:mod:`cableref.sim.network`) and run the same procedure through an ``AdsController``
    (``ads_mode`` ``"pose"`` or ``"cables"``) and an ``MjpegSource``, on the wall clock.

    ``watcher`` (the live view of :mod:`cableref.ui`): attached once the cell is perturbed, before
    the procedure; its stop request ends the run with status ``halted``.

    ``dry_run``: the procedure plans and checks its first correction and sends nothing (status
    ``dry_run``; the summary's ``planned``); ``confirm``: asked before every move of the
    procedure, False ends it with status ``declined``.

    ``pattern``: a pattern spec instead of the cell's, e.g. ``"scene"`` (the simulated cell then
    shows a textured plane where the board was, and the scene sensor references against it) or
    a ChArUco board. ``occlusion_fraction``: that fraction of the board hidden the whole run
    (``[sim] occlusion_fraction``).
    """
    if scenario not in SCENARIOS:
        raise InputError(f"scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
    if dry_run and estimate_rog:
        raise InputError("--dry-run: sends nothing, and --estimate-rog moves the platform")
    cfg = load_cell(
        cell_file if cell_file is not None else default_cell(scenario), camera_preset=camera_preset
    )
    sim = cfg.sim
    if seed is not None:
        sim = type(sim)(**{**sim.__dict__, "seed": int(seed)})
    if rog_error_deg is not None:
        sim = type(sim)(**{**sim.__dict__, "rog_error_deg": tuple(float(v) for v in rog_error_deg)})
    if drift_mm is not None:
        sim = type(sim)(**{**sim.__dict__, "drift_mm": tuple(float(v) for v in drift_mm)})
    if drift_deg is not None:
        sim = type(sim)(**{**sim.__dict__, "drift_deg": tuple(float(v) for v in drift_deg)})
    if capture_stamps is not None:
        sim = type(sim)(**{**sim.__dict__, "capture_stamps": bool(capture_stamps)})
    if occlusion_fraction is not None:
        if not 0.0 <= occlusion_fraction <= 0.9:
            raise InputError(f"--occlusion: must be in [0, 0.9], got {occlusion_fraction}")
        sim = type(sim)(**{**sim.__dict__, "occlusion_fraction": float(occlusion_fraction)})
    cfg = cfg.with_overrides(sim=sim).with_procedure(
        strategy=strategy, quick_measure=quick_measure, settle=settle
    )
    if pattern is not None:
        cfg = cfg.with_overrides(pattern=Pattern.parse(pattern))
    clock = VirtualClock() if fast and not network else RealClock()
    cell = SimCell(cfg, clock)

    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%f")
    run_dir = (
        Path(out) if out is not None else cfg.data_dir / "runs" / f"{stamp}-{scenario}-s{sim.seed}"
    )
    store = TargetStore(run_dir / "targets")
    sensor = make_sensor(cfg.camera, cfg.pattern)

    with referencing_run(run_dir, clock) as run, contextlib.ExitStack() as stack:
        log = run.log
        log.write(Event.DEMO, scenario=scenario, seed=sim.seed, cell=str(cfg.path), fast=fast)
        # 1. The manual installation: the true platform exactly at the target, then record.
        target_pose = np.r_[sim.target_position_m, np.radians(sim.target_orientation_deg)]
        cell.place_true(target_pose)
        controller: Controller = cell.controller
        camera: FrameSource = cell.camera
        drift = cell.drift
        if network:
            net = stack.enter_context(serve_cell(cell))
            controller, camera = net.connect(mode=ads_mode)
            stack.callback(controller.close)
            stack.callback(camera.close)
            drift = net.drift  # under the plant's lock (the PLC cycle runs in a thread)
            log.write(Event.NETWORK, **net.info(), ads_mode=ads_mode)
        elif not clock.virtual:
            # The first frame renders the pattern's texture (seconds on a loaded machine): on the
            # wall clock it would eat the first measurement window (serve_cell waits likewise).
            camera.latest(timeout=60.0)
        clock.sleep(cfg.procedure.settle_s)
        target = record_target(
            "home" if scenario == "homing" else "bracket",
            camera,
            sensor,
            clock,
            controller,
            proc=cfg.procedure,
            mounting=cfg.mounting,
            cell=str(cfg.path),
            limits=cfg.limits,
        )
        store.save(target, force=True)  # a reused --out: this demo's own target
        truth = cell.truth.target_pose
        log.write(Event.TARGET, name=target.name, c_m=target.c_m, true_pose=truth)

        # 2. The perturbation (drawn from the seed, or as given).
        d_mm, d_deg = default_perturbation(cfg)
        with halting_on_error(controller, log, clock=clock, phase="perturbation"):
            perturb(drift, controller, cfg.mounting, d_mm, d_deg, cfg.limits)
            clock.sleep(cfg.procedure.settle_s)
        before = error_entry(cell.true_pose, truth)
        log.write(
            Event.PERTURBED,
            drift_mm=list(d_mm),
            drift_deg=list(d_deg),
            true_pose=cell.true_pose,
            error_before=before,
        )

        # The configured R_og is off the truth by [sim] rog_error_deg.
        rt = CellRuntime(cfg, controller, camera, clock, sensor, sim=cell, R_og=cell.R_og_given)
        if watcher is not None:
            rt = watcher.attach(rt, target, log)

        # 2b. Optionally, R_og from probe moves instead of the configured (laser tracker) one.
        rog_estimate: dict[str, float] = {}
        if estimate_rog:

            def against_truth(est: RogEstimate) -> dict[str, float]:
                err = math.degrees(angle_between(est.R_og, cell.T_OG[:3, :3]))
                rog_estimate.update(
                    rog_estimate_error_deg=err, rog_estimate_spread_deg=est.spread_deg
                )
                return rog_estimate

            run.estimate_rog(rt, against_truth)

        # 3. The procedure.
        t_run = clock.now()
        res = run.reference(
            rt,
            target,
            progress=progress,
            stop=watcher.stop if watcher is not None else None,
            dry_run=dry_run,
            confirm=confirm,
        )
        after = error_entry(cell.true_pose, truth)
        summary = {
            "scenario": scenario,
            "strategy": cfg.procedure.strategy,
            "converged": res.converged,
            "status": res.status.label,
            "iterations": res.iterations,
            "sim_time_s": clock.now() - t_run,
            "run_dir": str(run_dir),
            "seed": sim.seed,
            "camera_preset": sim.camera,
            "settle_mode": cfg.procedure.settle_mode,
            "capture_stamps": sim.capture_stamps,
            "pattern": cfg.pattern.canonical_spec,
            "error_before": before,
            "error_after": after,
            "rog_error_deg": list(sim.rog_error_deg),
            "message": res.message,
            "dry_run": res.dry_run,
            "moves_sent": res.iterations,
            **({"planned": res.planned} if res.planned is not None else {}),
            **rog_estimate,
            **(
                {"learned_rog_error_deg": res.learned_rog_error_deg}
                if res.learned_rog_error_deg is not None
                else {}
            ),
        }
        log.write(Event.SUMMARY, **summary)
    html = run.report.get("report_html")  # absent when it could not be written
    summary["report"] = None if html is None else str(html)
    if run.report_error is not None:
        summary["report_error"] = run.report_error
    return summary


def eq16_norms(entry: dict[str, list[float]]) -> tuple[float, float]:
    """Position error norm (mm) and largest angle (deg) of an error entry."""
    return float(np.linalg.norm(entry["position_mm"])), float(
        max(abs(v) for v in entry["orientation_deg"])
    )


__all__ = ["SCENARIOS", "eq16_norms", "run_demo"]
