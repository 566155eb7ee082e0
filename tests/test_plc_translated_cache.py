"""The cache of the translated project: a miss translates and writes an entry, the next start
takes it (in a new process without importing blark), a corrupt entry is rebuilt, a re-save that
changes no code keeps the entry and a change of code makes a new one."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from cableref.plc import RecordingPlant, SimulatedPlc
from cableref.plc.project import default_project
from cableref.plc.st import cached


@pytest.fixture
def translated_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A translation cache of the test's own (the parse cache stays: no blark parse here)."""
    d = tmp_path / "st-translated"
    monkeypatch.setattr(cached, "cache_dir", lambda: d)
    return d


def _plc(robot: cr.Robot, project: Path | None = None) -> SimulatedPlc:
    return SimulatedPlc(robot, RecordingPlant(robot.ik(np.zeros(6))), project=project)


def test_miss_hit_and_corrupt_entry(ipanema: cr.Robot, translated_dir: Path) -> None:
    first = _plc(ipanema).fb.startup
    assert first is not None and not first.cached and first.entry is not None
    assert first.entry.parent == translated_dir and first.entry.is_file()
    again = _plc(ipanema)
    assert again.fb.startup is not None and again.fb.startup.cached
    assert again.fb.startup.entry == first.entry
    again.step(3)
    assert again.status().heartbeat == 4  # the FB runs from the cached translation
    first.entry.write_bytes(b"not a pickle")
    rebuilt = _plc(ipanema).fb.startup
    assert rebuilt is not None and not rebuilt.cached and rebuilt.entry == first.entry


def test_a_resave_keeps_the_entry_and_new_code_makes_another(
    ipanema: cr.Robot, tmp_path: Path, translated_dir: Path
) -> None:
    shipped = default_project()
    key = cached.cache_key(shipped, "FB_CableRefBridge", {})
    copy = tmp_path / "CableRef"
    shutil.copytree(shipped.parent, copy)
    main = copy / "POUs" / "MAIN.TcPOU"
    text = main.read_text(encoding="utf-8")
    main.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    assert cached.cache_key(copy / shipped.name, "FB_CableRefBridge", {}) == key
    main.write_text(text.replace("nCables := 8", "nCables := 6"), encoding="utf-8")
    assert cached.cache_key(copy / shipped.name, "FB_CableRefBridge", {}) != key
    assert cached.cache_key(shipped, "FB_CableRefBridge", {"GVL_CableRefParams.X": 1}) != key


CHILD = """
import sys
from pathlib import Path
import numpy as np
import cableref as cr
from cableref.plc import RecordingPlant, SimulatedPlc
from cableref.plc.st import cached
cached.cache_dir = lambda: Path(sys.argv[1])
robot = cr.Robot.from_toml(sys.argv[2])
plc = SimulatedPlc(robot, RecordingPlant(robot.ik(np.zeros(6))))
plc.step(10)
assert plc.fb.startup.cached, plc.fb.startup
assert "blark" not in sys.modules, "a warm start imported blark"
print(plc.status().heartbeat)
"""


@pytest.mark.slow
def test_a_warm_start_in_a_new_process_imports_no_blark(
    ipanema: cr.Robot, translated_dir: Path
) -> None:
    _plc(ipanema)  # the entry
    robot_file = Path(__file__).resolve().parents[1] / "examples" / "robots" / "ipanema3.toml"
    res = subprocess.run(
        [sys.executable, "-c", CHILD, str(translated_dir), str(robot_file)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "11"
