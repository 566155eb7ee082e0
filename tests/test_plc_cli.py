"""``cableref sim serve`` (the simulated PLC on port 48898, for a bounded time)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cableref.cli import app
from conftest import IPANEMA

# sim serve in process: the simulated PLC on port 48898
pytestmark = pytest.mark.ads


def test_sim_serve_runs_for_seconds() -> None:
    result = CliRunner().invoke(
        app, ["sim", "serve", "--robot", str(IPANEMA), "--seconds", "0.3", "--json"]
    )
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout.strip().splitlines()[-1])
    assert info["tcp_port"] == 48898 and info["ams_port"] == 851
    assert info["ams_net_id"] == "127.0.0.1.1.1"
    assert info["cycles"] >= 200


def test_sim_serve_needs_a_robot() -> None:
    result = CliRunner().invoke(app, ["sim", "serve", "--seconds", "0"])
    assert result.exit_code != 0
