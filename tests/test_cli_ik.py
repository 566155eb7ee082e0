"""The `cableref ik` command, run as a user would (subprocess)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import cableref as cr
from conftest import IPANEMA

pytestmark = pytest.mark.cli


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args], capture_output=True, text=True, timeout=60
    )


def test_ik_json_units(ipanema: cr.Robot) -> None:
    p = run("ik", str(IPANEMA), "--pose", "100,-50,1000,1,2,3", "--mm", "--deg", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    x = [0.1, -0.05, 1.0, math.radians(1), math.radians(2), math.radians(3)]
    np.testing.assert_allclose(out["lengths_m"], ipanema.ik(x), atol=1e-12)
    d = ipanema.ik_details(x)
    np.testing.assert_allclose(out["wrap_deg"], np.degrees(d.wrap_angles), atol=1e-9)
    assert out["within_limits"] is True


@pytest.mark.slow
def test_ik_table_and_errors() -> None:
    p = run("ik", str(IPANEMA), "--pose", "0,0,0,0,0,0")
    assert p.returncode == 0 and "IPAnema 3" in p.stdout and "swivel" in p.stdout
    p = run("ik", str(IPANEMA), "--pose", "0,0,x,0,0,0")
    assert p.returncode == 2 and "--pose" in p.stderr and "Traceback" not in p.stderr
    p = run("ik", "missing.toml")
    assert p.returncode == 2 and "not found" in p.stderr
    p = run("ik", "--help")
    assert p.returncode == 0 and "--pose" in p.stdout
