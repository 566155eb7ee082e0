from __future__ import annotations

from pathlib import Path

import pytest

import _lanes

pytest_plugins = ["pytester"]  # tests/test_lanes.py

ROOT = Path(__file__).resolve().parents[1]
IPANEMA = ROOT / "examples" / "robots" / "ipanema3.toml"


def pytest_configure(config: pytest.Config) -> None:
    # the lanes' check: a test that runs the command line, ADS or the browser is marked so
    config.pluginmanager.register(_lanes, "cableref-lanes")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # Under pytest-xdist (pyproject's addopts: -n auto --dist loadgroup) the ADS tests share
    # one group, so one worker runs them one after another: port 48898 is one per machine.
    for item in items:
        if item.get_closest_marker("ads") is not None:
            item.add_marker(pytest.mark.xdist_group("ads"))


@pytest.fixture(scope="session")
def ipanema():  # type: ignore[no-untyped-def]
    import cableref as cr

    return cr.Robot.from_toml(IPANEMA)


def pytest_report_header() -> str | None:
    # The ADS tests share port 48898, which Linux may hand out as an ephemeral port: a client
    # reconnecting to a stopped server can then connect to itself and hold the port for a
    # minute. .ci/run reserves it; say so when a run here has it unreserved.
    path = Path("/proc/sys/net/ipv4/ip_local_reserved_ports")
    try:
        text = path.read_text(encoding="ascii")
    except OSError:
        return None
    for part in text.strip().split(","):
        lo, _, hi = part.partition("-")
        if lo.isdigit() and int(lo) <= 48898 <= int(hi or lo):
            return "ADS port 48898: reserved"
    return (
        "ADS port 48898: not reserved (a rare self-connect can hold it; as root: "
        "sysctl -w net.ipv4.ip_local_reserved_ports=48898)"
    )
