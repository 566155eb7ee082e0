"""Recovery after a stop (issue 25): a PLC whose streamed (``cables``) move was stopped part-way
does not know its pose; ``plc status`` says so and names the command, every run refuses in one
line naming it, and ``cableref plc reset`` re-references the pose from the held set-points
(SET_POSE), after which a MOVE_POSE runs again. Through the real command line in a subprocess."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from cableref.app.cell import load_cell
from cableref.plc import AdsController, SimulatedPlc
from cableref.plc.interface import CYCLE_S, Command, State
from cableref.robot.trajectory import Trajectory
from test_stop_path import ads_cell, cli_run, free_port, wait_port_free

pytestmark = [pytest.mark.ads, pytest.mark.cli, pytest.mark.slow]


def test_a_cables_move_stopped_part_way_is_recovered_by_plc_reset(tmp_path: Path) -> None:
    cell = ads_cell(tmp_path, free_port(), "cables")
    cfg = load_cell(cell)
    wait_port_free()
    with SimulatedPlc(cfg.robot) as plc:
        with AdsController.connect(cfg.robot, **plc.address, mode="cables") as ctrl:
            start = ctrl.commanded_pose()
            traj = Trajectory(cfg.robot, start, start + [0.02, 0, 0.01, 0, 0, 0.01], duration=1.0)
            ctrl.move_along(traj)
            time.sleep(0.4)
            assert ctrl.halt() == "acknowledged"
        st = plc.status()
        assert st.state == State.IDLE and not st.pose_valid and 0 < st.ring_read < st.total_count
        stopped_at = traj.at((st.ring_read - 1) * CYCLE_S).pose

        said = cli_run(["plc", "status", "--cell", str(cell)], tmp_path)
        assert said.returncode == 0, said.stderr
        assert "pose UNKNOWN" in said.stderr
        assert f"re-reference the pose with: cableref plc reset --cell {cell}" in said.stderr
        # a run refuses before anything moves, in one line naming the recovery
        refused = cli_run(["target", "record", "home", "--cell", str(cell)], tmp_path)
        lines = refused.stderr.strip().splitlines()
        assert refused.returncode == 2 and len(lines) == 1, refused.stderr
        assert "does not know its pose" in lines[0]
        assert f"`cableref plc reset --cell {cell}`" in lines[0]

        reset = cli_run(["plc", "reset", "--cell", str(cell), "--json"], tmp_path)
        assert reset.returncode == 0, reset.stderr
        out = json.loads(reset.stdout)
        assert out["rereferenced"] and not out["before"]["pose_valid"] and out["pose_valid"]
        # the pose is the FK of the held set-points: where the trajectory stopped
        assert np.allclose(out["pose"], stopped_at, atol=1e-7), (out["pose"], stopped_at)
        assert Command.SET_POSE in [c.command for c in plc.latched[-3:]]
        # a second reset finds nothing to do, and the next move from that pose runs
        again = cli_run(["plc", "reset", "--cell", str(cell), "--json"], tmp_path)
        assert again.returncode == 0 and not json.loads(again.stdout)["rereferenced"]
        with AdsController.connect(cfg.robot, **plc.address, mode="pose") as ctrl:
            pose = ctrl.commanded_pose()
            ctrl.move_along(Trajectory(cfg.robot, pose, start, duration=0.2))
            ctrl.wait_idle(10.0)
        st = plc.status()
        assert st.state == State.DONE and st.pose_valid
        assert np.allclose(st.pose[:], start, atol=1e-9)
