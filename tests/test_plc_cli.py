"""``cableref sim serve`` (the simulated PLC on port 48898, for a bounded time)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from cableref.cli import app
from conftest import IPANEMA

# sim serve in process: the simulated PLC on port 48898
pytestmark = pytest.mark.ads


@pytest.mark.cli
@pytest.mark.slow
def test_sim_serve_prints_its_address_as_soon_as_it_listens() -> None:
    # a client waits for the address: it comes while the PLC serves, the counters at the end
    proc = subprocess.Popen(
        [sys.executable, "-m", "cableref", "sim", "serve", "--robot", str(IPANEMA)]
        + ["--seconds", "4", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert proc.poll() is None, "the address came only once it stopped"
        info = json.loads(line)
        assert info["tcp_port"] == 48898 and info["ams_port"] == 851
        assert info["ams_net_id"] == "127.0.0.1.1.1"
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert out.strip() == ""  # one JSON object on stdout, that one
    cycles = int(re.search(r"(\d+) cycles", err).group(1))  # type: ignore[union-attr]
    assert cycles >= 1000  # the 1 ms cycle ran while it served


def test_sim_serve_needs_a_robot() -> None:
    result = CliRunner().invoke(app, ["sim", "serve", "--seconds", "0"])
    assert result.exit_code != 0
