"""docs/commissioning.md says only what the command line does: every ``cableref`` command line in
it names a real command with real flags (checked against the command line's own definition, the
one ``--help`` prints), its example cell file loads, and its ``[ads]`` keys are the cell's."""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import click
import pytest
import typer.main

from cableref.app.cell import load_cell
from cableref.base.errors import ConfigError
from cableref.cli.app import app

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "commissioning.md"


def _command_lines(text: str) -> list[str]:
    """The ``cableref ...`` command lines of a markdown text: the lines of its fenced ``sh``
    blocks and its inline code spans that start with ``cableref``."""
    lines: list[str] = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        joined = block.replace("\\\n", " ")  # continuation lines
        lines += [ln.split("#", 1)[0].strip() for ln in joined.splitlines()]
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    lines += [" ".join(span.split()) for span in re.findall(r"`([^`]+)`", prose)]
    return [ln for ln in lines if ln.startswith("cableref ")]


def _resolve(line: str) -> tuple[Any, list[str]]:
    """The command a line runs and the rest of its words."""
    words = shlex.split(line)[1:]
    cmd: Any = typer.main.get_command(app)
    ctx = click.Context(cmd)
    while hasattr(cmd, "list_commands") and words and words[0] in cmd.list_commands(ctx):
        cmd = cmd.get_command(ctx, words.pop(0))
        assert cmd is not None
    # A group alone (`cableref demo`) names its commands; with more words, one must be its own.
    assert not (hasattr(cmd, "list_commands") and words), f"{line!r}: no such command"
    return cmd, words


def _flags(cmd: Any) -> set[str]:
    out = {"--help"}
    for p in cmd.params:
        if p.param_type_name == "option":
            out |= set(p.opts) | set(p.secondary_opts)
    return out


def test_the_guide_has_the_steps_and_is_linked_from_the_readme() -> None:
    text = GUIDE.read_text()
    assert "To be written" not in text
    for heading in (
        "## The PLC route",
        "## The camera and its calibration",
        "## The cell file",
        "## Latency",
        "## Recording the target",
        "## Dry run",
        "## Confirmed runs",
        "## Unattended runs",
    ):
        assert heading in text
    assert "plc/CableRef/" in text and "AMS net id" in text
    assert "(docs/commissioning.md)" in (ROOT / "README.md").read_text()


def test_every_command_line_of_the_guide_is_a_real_command_with_real_flags() -> None:
    lines = _command_lines(GUIDE.read_text())
    assert len(lines) > 20
    seen = set()
    for line in lines:
        cmd, words = _resolve(line)
        seen.add(cmd.name)
        flags = _flags(cmd)
        for w in words:
            if w.startswith("-"):
                assert w.split("=", 1)[0] in flags, f"{line!r}: {cmd.name} has no {w}"
    for name in ("status", "calibrate", "latency", "record", "home", "view", "reset"):
        assert name in seen


def test_the_guide_example_cell_loads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = GUIDE.read_text()
    section = text[text.index("## The cell file") : text.index("## Latency")]
    cell = re.findall(r"```toml\n(.*?)```", section, flags=re.S)[0]
    (tmp_path / "robot.toml").write_text((ROOT / "examples/robots/ipanema3.toml").read_text())
    (tmp_path / "camera.yaml").write_text(
        "image_width: 1280\nimage_height: 720\ncamera_name: lab\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [1100.0, 0.0, 640.0, 0.0, 1100.0, 360.0, 0.0, 0.0, 1.0]\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.08, 0.02, 0.0, 0.0, 0.0]\n"
    )
    (tmp_path / "cell.toml").write_text(cell)
    monkeypatch.chdir(tmp_path)
    cfg = load_cell(tmp_path / "cell.toml")
    assert cfg.controller == "ads" and cfg.procedure.settle_mode == "still"
    assert cfg.ads.local_ams_net_id == "192.168.0.10.1.1"
    assert cfg.procedure.max_total_correction_mm == 20.0
    bad = cell.replace('local_ams_net_id = "192.168.0.10.1.1"', 'local_ams_net_id = "192.168.0.10"')
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(ConfigError, match="ads.local_ams_net_id"):
        load_cell(tmp_path / "bad.toml")
