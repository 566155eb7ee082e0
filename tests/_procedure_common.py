"""Helpers of the procedure tests: a fast cell, a recorded target, a drift, a referencing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from cableref.app.cell import load_cell
from cableref.app.runtime import CellRuntime, default_perturbation, open_cell, perturb
from cableref.app.workflow import referencing_run
from cableref.procedure.run import record_target
from cableref.procedure.targets import Target

ROOT = Path(__file__).resolve().parents[1]
HOMING = ROOT / "examples" / "cells" / "homing.toml"
FACADE = ROOT / "examples" / "cells" / "facade.toml"


def fast_cfg(path: Path = HOMING, tmp: Path | None = None, **proc: object):  # type: ignore[no-untyped-def]
    cfg = load_cell(path)
    proc.setdefault("window_s", 1.0)
    cfg = cfg.with_overrides(procedure=dataclasses.replace(cfg.procedure, **proc))
    if tmp is not None:
        cfg = cfg.with_overrides(data_dir=tmp)
    return cfg


def record(rt: CellRuntime, name: str = "home") -> Target:
    return record_target(name, rt.rig)


def reference(rt: CellRuntime, target: Target, tmp: Path, R_og: object = None):  # type: ignore[no-untyped-def]
    """Run the procedure; ``R_og`` defaults to the runtime's (on the simulator: the given one,
    off the truth by ``[sim] rog_error_deg``)."""
    with referencing_run(tmp, rt.clock, report=False) as run:
        return run.reference(rt, target, R_og=None if R_og is None else np.asarray(R_og))


def drifted(cfg, d_mm=(1.0, -1.0, -8.0), d_deg=(0.2, -0.1, 0.3)):  # type: ignore[no-untyped-def]
    """A simulated cell with the target recorded, then the home drifted by ``d_mm``, ``d_deg``
    (None: the cell's own perturbation, as the demo draws it from the seed)."""
    rt = open_cell(cfg, fast=True)
    target = record(rt)
    if d_mm is None:
        perturb(rt.sim.drift, rt.controller, cfg.mounting, *default_perturbation(cfg), cfg.limits)
    else:
        rt.sim.drift(np.array(d_mm) / 1000, np.radians(d_deg))
    rt.clock.sleep(cfg.procedure.settle_s)  # the camera sees the drifted platform from now on
    return rt, target
