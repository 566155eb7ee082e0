"""The lanes' check (tests/_lanes.py): an unmarked test that runs the command line, ADS or the
browser fails, naming the marker; marked, it passes."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

import _lanes

INNER = """
import socket, subprocess, sys
import pytest
import _lanes

# what the check sees of the command line, run by a program that does nothing at once
CLI = ["true", "-c", "from cableref.cli import main; main()"]

def test_cli():
    subprocess.run([*CLI, "ik", "robot.toml"], check=True)

def test_cli_of_a_plc():
    subprocess.run([*CLI, "plc", "status"], check=True)

def test_browser():
    subprocess.run([r"{driver}"], check=True)

def test_bind(monkeypatch):
    monkeypatch.setattr(_lanes, "ADS_PORT", {port})
    with socket.socket() as s:
        s.bind(("127.0.0.1", {port}))

def test_nothing():
    subprocess.run(["true", "-c", "import cableref"], check=True)

@pytest.fixture(scope="module")
def served():
    subprocess.run([*CLI, "sim", "serve"], check=True)

def test_module_fixture(served):
    pass
"""

MARKS = {
    "test_cli": "cli",
    "test_cli_of_a_plc": "cli, ads",
    "test_browser": "browser",
    "test_bind": "ads",
    "test_module_fixture": "cli, ads",
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _inner(pytester: pytest.Pytester, tmp_path: Path, marked: bool) -> pytest.RunResult:
    driver = tmp_path / "chromedriver"
    driver.write_text("#!/bin/sh\nexit 0\n", encoding="ascii")
    driver.chmod(0o755)
    code = INNER.format(driver=driver, port=_free_port())
    if marked:
        for name, kinds in MARKS.items():
            marks = "".join(f"@pytest.mark.{k}\n" for k in kinds.split(", "))
            code = code.replace(f"def {name}(", f"{marks}def {name}(")
    pytester.makepyfile(test_inner=code)
    pytester.makeconftest(
        "import _lanes\n\n"
        "def pytest_configure(config):\n"
        "    config.pluginmanager.register(_lanes, 'cableref-lanes')\n"
    )
    pytester.makeini(
        "[pytest]\naddopts = --strict-markers\nmarkers =\n    ads\n    cli\n    browser\n"
    )
    return pytester.runpytest_inprocess("-p", "no:cacheprovider", "-p", "no:hypothesispytest")


def test_unmarked_tests_that_run_the_cli_ads_or_the_browser_fail(
    pytester: pytest.Pytester, tmp_path: Path
) -> None:
    res = _inner(pytester, tmp_path, marked=False)
    res.assert_outcomes(passed=1, failed=4, errors=1)
    text = res.stdout.str()
    assert "test_cli is not marked for its lane: @pytest.mark.cli (it starts" in text
    assert (
        "test_cli_of_a_plc is not marked" in text
        and "@pytest.mark.ads (it starts a command line that uses ADS" in text
    )
    assert "test_browser is not marked for its lane: @pytest.mark.browser" in text
    assert "@pytest.mark.ads (it socket bind on port" in text
    # the module fixture's setup counts for the first test that requests it (an error)
    assert "ERROR test_inner.py::test_module_fixture" in text


def test_marked_tests_pass(pytester: pytest.Pytester, tmp_path: Path) -> None:
    _inner(pytester, tmp_path, marked=True).assert_outcomes(passed=6)


def test_the_command_line_is_recognized(tmp_path: Path) -> None:
    assert _lanes._cli_args(["/usr/bin/python3", "-m", "cableref", "ik"]) == ["ik"]
    assert _lanes._cli_args(["python", "-c", "from cableref.cli import main; main()", "home"]) == [
        "home"
    ]
    assert _lanes._cli_args(["/venv/bin/cableref", "demo"]) == ["demo"]
    assert _lanes._cli_args(["python", "-c", "import cableref.procedure"]) is None
    assert _lanes._cli_args(["python", "-m", "pytest"]) is None
    assert _lanes._cli_uses_ads(["demo", "homing", "--network"])
    assert not _lanes._cli_uses_ads(["demo", "homing", "--real-time"])
    cell = tmp_path / "ads.toml"
    cell.write_text('[cell]\ncontroller = "ads"\n', encoding="utf-8")
    assert _lanes._cli_uses_ads(["home", "--cell", str(cell)])
    cell.write_text('[cell]\ncontroller = "sim"\n', encoding="utf-8")
    assert not _lanes._cli_uses_ads(["home", "--cell", str(cell)])
