from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
IPANEMA = ROOT / "examples" / "robots" / "ipanema3.toml"


@pytest.fixture(scope="session")
def ipanema():  # type: ignore[no-untyped-def]
    import cableref as cr

    return cr.Robot.from_toml(IPANEMA)
