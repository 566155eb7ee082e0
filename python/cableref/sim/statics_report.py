"""``cableref sim statics``: what the cell's plant does at one commanded pose (a design aid).

The nominal (commanded) lengths of the pose, the true pose those lengths give on the cell's
plant, the error between the two, each cable's tension and sag and the platform's lowest
eigenfrequencies (docs/DESIGN.md, "The physical plant").
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref.base.arrays import pose6
from cableref.base.clock import VirtualClock
from cableref.sim.cell import SimCell, pose_difference
from cableref.sim.config import SimSetup
from cableref.sim.plant import PhysicalPlant
from cableref.sim.statics import eigenfrequencies_hz, mass_matrix


def statics_report(setup: SimSetup, pose: ArrayLike) -> dict[str, Any]:
    """The statics of ``setup``'s plant at the commanded ``pose`` (m, rad), as a JSON object."""
    x = pose6(pose, "--pose")
    cell = SimCell(setup, VirtualClock())
    lengths = cell.nominal.ik(x)
    plant = cell.plant
    out: dict[str, Any] = {
        "plant": setup.sim.plant,
        "robot": cell.nominal.name,
        "pose": [float(v) for v in x],
        "commanded_lengths_m": [float(v) for v in lengths],
    }
    t0 = time.perf_counter()
    if isinstance(plant, PhysicalPlant):
        st = plant.solve(lengths, guess=x)
        true_pose = st.pose
        freqs = eigenfrequencies_hz(st.stiffness, mass_matrix(true_pose, plant.model))
        extra: dict[str, Any] = {
            "tension_n": [float(v) for v in st.tension_platform_n],
            "tension_pulley_n": [float(v) for v in st.tension_pulley_n],
            "sag_mm": [float(v) * 1000.0 for v in st.sag_m],
            "slack_cables": st.slack_cables,
            "eigenfrequencies_hz": [float(v) for v in freqs],
            "residual_n": st.residual_n,
            "iterations": st.iterations,
        }
    else:
        true_pose = plant.pose_for(lengths, x)
        extra = {
            "tension_n": None,
            "tension_pulley_n": None,
            "sag_mm": None,
            "slack_cables": [],
            "eigenfrequencies_hz": None,
            "residual_n": None,
            "iterations": None,
        }
    solve_ms = (time.perf_counter() - t0) * 1000.0
    dp, da = pose_difference(true_pose, x)
    out["true_pose"] = [float(v) for v in true_pose]
    out["error_mm"] = [float(v) * 1000.0 for v in dp]
    out["error_deg"] = [float(v) for v in np.degrees(da)]
    out.update(extra)
    out["solve_ms"] = solve_ms
    return out


__all__ = ["statics_report"]
