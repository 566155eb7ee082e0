"""What a run is given (issue 24, item 3): the Rig, the self-validating ProcedureConfig, the demo's
options object, the one exit-code mapping and the command line's shared options."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

import cableref as cr
from cableref.app.cell import PACKAGE_DATA, default_cell, load_cell
from cableref.app.demo import DemoOptions
from cableref.app.runtime import open_cell
from cableref.base.errors import DeviceError, InputError
from cableref.cli._common import EXIT_HALTED, EXIT_NOT_CONVERGED, exit_code
from cableref.procedure.config import ProcedureConfig
from cableref.procedure.rig import Rig
from cableref.procedure.run import RunStatus

ROBOT = PACKAGE_DATA / "robots" / "ipanema3.toml"

BAD_PROCEDURE: list[tuple[dict[str, Any], str]] = [
    ({"window_s": -1.0}, r"procedure\.window_s: must be > 0, got -1"),
    ({"window_s": 1e9}, r"procedure\.window_s: must be in \(0, 600\], got 1e\+09"),
    ({"settle_s": math.nan}, r"procedure\.settle_s: must be a finite number"),
    ({"settle_s": "2"}, r"procedure\.settle_s: must be a finite number"),
    ({"min_frames": 0}, r"procedure\.min_frames: must be >= 1, got 0"),
    ({"max_iterations": 2.5}, r"procedure\.max_iterations: must be an integer"),
    ({"max_iterations": True}, r"procedure\.max_iterations: must be an integer"),
    ({"still_frames": 1}, r"procedure\.still_frames: must be >= 2"),
    ({"threshold_angle_deg": 0.0}, r"procedure\.threshold_angle_deg: must be > 0"),
    ({"early_stop_fraction": 1.0}, r"procedure\.early_stop_fraction: must be in \[0, 1\)"),
    ({"early_stop_fraction": -0.1}, r"procedure\.early_stop_fraction: must be >= 0"),
    ({"max_total_correction_deg": 181.0}, r"procedure\.max_total_correction_deg: must be in"),
    ({"strategy": "newton"}, r"procedure\.strategy: must be one of paper, geodesic, jacobian"),
    ({"settle_mode": "sometimes"}, r"procedure\.settle_mode: must be one of fixed, timestamps"),
    ({"lever_guess_m": (0.0, 0.1)}, r"procedure\.lever_guess_m: must be a list of 3 numbers"),
    ({"lever_guess_m": (0.0, math.inf, 0.0)}, r"procedure\.lever_guess_m\[1\]: must be a finite"),
]


@pytest.mark.parametrize(("kw", "match"), BAD_PROCEDURE, ids=[m for _, m in BAD_PROCEDURE])
def test_procedure_config_checks_itself(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(cr.ConfigError, match=match):
        ProcedureConfig(**kw)
    with pytest.raises(cr.ConfigError, match=match):  # a replaced config is checked too
        dataclasses.replace(ProcedureConfig(), **kw)


def test_procedure_config_defaults_and_conversions() -> None:
    p = ProcedureConfig()
    assert (p.window_s, p.settle_s, p.strategy, p.settle_mode) == (2.5, 2.0, "paper", "fixed")
    q = ProcedureConfig(settle_s=1, lever_guess_m=[0, 0.1, 0])  # type: ignore[arg-type]
    assert isinstance(q.settle_s, float) and q.lever_guess_m == (0.0, 0.1, 0.0)
    # every numeric field carries its bounds beside its default
    for f in dataclasses.fields(ProcedureConfig):
        if not isinstance(f.default, str | tuple):
            assert "range" in f.metadata, f.name
    # an option that overrides a field is named in its error
    with pytest.raises(cr.ConfigError, match=r"^--window-s: must be in \(0, 600\]"):
        ProcedureConfig.checked("window_s", 1e9, "--window-s")
    assert ProcedureConfig.checked("window_s", 3, "--window-s") == 3.0


def _cell(tmp_path: Path, procedure: str) -> Path:
    text = default_cell("homing").read_text(encoding="utf-8")
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{ROBOT.as_posix()}"')
    text = text.replace(
        'data_dir = "cableref-data"', f'data_dir = "{(tmp_path / "data").as_posix()}"'
    )
    lines = text.splitlines()
    start = lines.index("[procedure]")
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("["))
    given = {ln.split("=")[0].strip() for ln in procedure.splitlines()}
    keep = [ln for ln in lines[start + 1 : end] if ln.split("=")[0].strip() not in given]
    lines[start + 1 : end] = [*procedure.splitlines(), *keep]
    p = tmp_path / "cell.toml"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("divergence_iterations = 0", r"procedure\.divergence_iterations: must be >= 1"),
        ("timeout_s = 1e6", r"procedure\.timeout_s: must be in \(0, 86400\]"),
        ('strategy = "newton"', r"procedure\.strategy: must be one of"),
        ("vibration_settle_s = -0.1", r"procedure\.vibration_settle_s: must be > 0"),
        ("lever_guess_m = [0, 0]", r"procedure\.lever_guess_m: must be a list of 3 numbers"),
        ("no_such_key = 1", r"procedure\.no_such_key: unknown key"),
    ],
)
def test_a_bad_procedure_value_in_a_cell_file(tmp_path: Path, line: str, match: str) -> None:
    cell = _cell(tmp_path, line)
    with pytest.raises(cr.ConfigError, match=match) as info:
        load_cell(cell)
    assert str(info.value).startswith(str(cell)) and "\n" not in str(info.value)


def test_a_cell_file_builds_its_procedure_config(tmp_path: Path) -> None:
    cfg = load_cell(_cell(tmp_path, "stall_iterations = 7\nlever_guess_m = [0, 0, 0.3]"))
    assert cfg.procedure == ProcedureConfig(
        **{**dataclasses.asdict(cfg.procedure), "stall_iterations": 7}
    )
    assert cfg.procedure.lever_guess_m == (0.0, 0.0, 0.3)
    with pytest.raises(cr.ConfigError, match=r"^--strategy: must be one of"):
        cfg.with_procedure(strategy="newton")
    with pytest.raises(cr.ConfigError, match=r"^--settle: must be one of"):
        cfg.with_procedure(settle="sometimes")
    assert cfg.with_procedure(quick_measure=True, settle="still").procedure.settle_mode == "still"


def test_the_rig_of_a_cell(tmp_path: Path) -> None:
    cfg = load_cell(_cell(tmp_path, ""))
    with open_cell(cfg, fast=True) as rt:
        rig = rt.rig
        assert (rig.controller, rig.source, rig.sensor, rig.clock) == (
            rt.controller,
            rt.source,
            rt.sensor,
            rt.clock,
        )
        assert (rig.proc, rig.limits, rig.mounting) == (cfg.procedure, cfg.limits, cfg.mounting)
        assert rig.camera_latency_s == cfg.camera_latency_s
        with pytest.raises(dataclasses.FrozenInstanceError):
            rig.mounting = "camera_on_platform"  # type: ignore[misc]
        with pytest.raises(InputError, match="mounting: must be one of"):
            dataclasses.replace(rig, mounting="camera_on_the_wall")  # type: ignore[arg-type]
        with pytest.raises(InputError, match="proc: expected a ProcedureConfig"):
            dataclasses.replace(rig, proc={"window_s": 1.0})  # type: ignore[arg-type]
        with pytest.raises(InputError, match="camera_latency_s"):
            dataclasses.replace(rig, camera_latency_s=-1.0)
        assert rig.with_sensor(rt.sensor) == rig
        assert isinstance(rig, Rig)


def test_demo_options_check_themselves() -> None:
    o = DemoOptions("homing", drift_mm=[1, 2, 3], out="runs/x")  # type: ignore[arg-type]
    assert o.drift_mm == (1.0, 2.0, 3.0) and o.out == Path("runs/x")
    assert o.sim_overrides() == {"drift_mm": (1.0, 2.0, 3.0)}
    o2 = dataclasses.replace(o, seed=4, capture_stamps=False, occlusion_fraction=0.3)
    assert o2.sim_overrides() == {
        "seed": 4,
        "drift_mm": (1.0, 2.0, 3.0),
        "capture_stamps": False,
        "occlusion_fraction": 0.3,
    }
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.seed = 1  # type: ignore[misc]
    with pytest.raises(InputError, match="scenario must be one of homing, facade"):
        DemoOptions("garage")
    with pytest.raises(InputError, match="--dry-run: sends nothing, and --estimate-rog"):
        DemoOptions("homing", dry_run=True, estimate_rog=True)
    with pytest.raises(InputError, match=r"--occlusion: must be in \[0, 0.9\], got 0.95"):
        DemoOptions("facade", occlusion_fraction=0.95)
    with pytest.raises(InputError, match="--seed: must be >= 0"):
        DemoOptions("facade", seed=-1)
    with pytest.raises(InputError, match="--drift-deg: must be a list of 3 numbers"):
        DemoOptions("homing", drift_deg=(1.0, 2.0))  # type: ignore[arg-type]


def test_one_exit_code_per_status() -> None:
    statuses = [s.label for s in RunStatus.all()]
    codes = {s: exit_code(s) for s in statuses}
    assert codes["converged"] == codes["dry_run"] == 0
    assert codes["halted"] == EXIT_HALTED == 4
    assert {s for s, c in codes.items() if c == EXIT_NOT_CONVERGED == 3} == set(statuses) - {
        "converged",
        "dry_run",
        "halted",
    }


def test_errors_exported_and_options_declared_once() -> None:
    assert cr.InputError is InputError and cr.DeviceError is DeviceError
    assert {"InputError", "DeviceError"} <= set(cr.__all__)
    cli = Path(cr.__file__).parent / "cli"
    for opt in ('"--json"', '"--cell"', '"--fast/--real-time"', '"--quiet"'):
        where = [p.name for p in sorted(cli.glob("*.py")) if opt in p.read_text(encoding="utf-8")]
        assert where == ["_common.py"], (opt, where)


def test_sim_config_checks_itself(tmp_path: Path) -> None:
    from cableref.sim.config import SimConfig

    for kw, match in [
        ({"fps": 0.0}, r"sim\.fps: must be > 0"),
        ({"fps": 1e6}, r"sim\.fps: must be in \(0, 240\]"),
        ({"seed": -1}, r"sim\.seed: must be >= 0"),
        ({"jpeg_quality": 101}, r"sim\.jpeg_quality: must be in \[1, 100\]"),
        ({"noise_std": -0.1}, r"sim\.noise_std: must be >= 0"),
        ({"vibration_decay_s": 0.0}, r"sim\.vibration_decay_s: must be > 0"),
        ({"capture_stamps": 1}, r"sim\.capture_stamps: must be true or false"),
        ({"drift_mm": (1.0, 2.0)}, r"sim\.drift_mm: must be a list of 3 numbers"),
    ]:
        with pytest.raises(cr.ConfigError, match=match):
            SimConfig(**kw)
    assert SimConfig(drift_mm=[1, 2, 3]).drift_mm == (1.0, 2.0, 3.0)  # type: ignore[arg-type]
    assert SimConfig().drift_mm is None
    # through a cell file, before a camera preset's values could hide the file's own
    text = _cell(tmp_path, "").read_text(encoding="utf-8").replace("fps = 30.0", "fps = 1e6")
    (tmp_path / "cell.toml").write_text(text, encoding="utf-8")
    with pytest.raises(cr.ConfigError, match=r"cell\.toml: sim\.fps: must be in"):
        load_cell(tmp_path / "cell.toml", camera_preset="paper")


def test_one_summary_of_a_run(tmp_path: Path) -> None:
    import numpy as np

    from cableref.app.workflow import referencing_run
    from cableref.base.clock import VirtualClock
    from cableref.procedure.run import ReferenceResult, RunStatus

    with referencing_run(tmp_path / "run", VirtualClock(), report=False) as run:
        with pytest.raises(cr.ProcedureError, match="no result yet"):
            run.summary()
        run.result = ReferenceResult(
            RunStatus.Stalled, 2, "no progress", np.zeros(6), np.ones(6), 1.5
        )
        inside = run.summary(scenario="homing")
    assert "report" not in inside  # the report comes once the run's block has ended
    assert inside["scenario"] == "homing" and inside["run_dir"] == str(tmp_path / "run")
    after = run.summary()
    assert after["report"] is None and "report_error" not in after
    assert {k: after[k] for k in run.result.to_dict()} == run.result.to_dict()
    assert exit_code(after["status"]) == EXIT_NOT_CONVERGED
