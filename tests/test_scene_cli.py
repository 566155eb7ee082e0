"""The scene through the real command line: the demo with ``--pattern scene``, and a scene
target recorded by one process and referenced (with R_og from probe moves) by another."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.cli, pytest.mark.slow]

CELLS = Path(__file__).resolve().parents[1] / "examples" / "cells"


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
    )


def test_demo_facade_pattern_scene(tmp_path: Path) -> None:
    p = _cli(
        "demo", "facade", "--pattern", "scene", "--strategy", "jacobian", "--json",
        "--out", str(tmp_path / "run"), cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["converged"] and out["pattern"] == "scene:orb"
    assert np.abs(out["error_after"]["position_mm"]).max() < 0.3
    assert np.abs(out["error_after"]["orientation_deg"]).max() < 0.02
    target = json.loads((tmp_path / "run" / "targets" / "bracket.json").read_text())
    assert target["extra"]["scene"]["scale_source"] == "probe"


def test_record_then_reference_a_scene_cell(tmp_path: Path) -> None:
    cell = str(CELLS / "facade-scene.toml")
    p = _cli("target", "record", "panel", "--cell", cell, "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["pattern"] == "scene:orb"
    p = _cli("reference", "panel", "--cell", cell, "--estimate-rog", "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["status"] == "converged" and "rog_estimate" in out
