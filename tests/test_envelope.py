"""The envelope (``procedure.max_total_correction_mm`` / ``_deg``): a correction that would take the
commanded pose further from the run's start pose than either bound is refused before sending, and
the run ends with status ``envelope`` naming the bound; a bad bound in a cell file is one line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from _procedure_common import HOMING, ROOT, drifted, fast_cfg
from _records import records
from cableref.app.cell import load_cell
from cableref.app.workflow import referencing_run
from cableref.procedure.records import CommandRecord, EndRecord
from cableref.procedure.run import RunStatus
from cableref.robot.rotation import angle_between, matrix_from_euler


def _distance(a: object, b: object) -> tuple[float, float]:
    pa, pb = np.asarray(a, np.float64), np.asarray(b, np.float64)
    mm = float(np.linalg.norm(pa[:3] - pb[:3])) * 1000.0
    deg = math.degrees(angle_between(matrix_from_euler(pa[3:]), matrix_from_euler(pb[3:])))
    return mm, deg


@pytest.mark.parametrize(
    ("bound", "limit", "drift_mm", "drift_deg"),
    [
        ("max_total_correction_mm", 0.5, (1.0, -1.0, -8.0), (0.2, -0.1, 0.3)),
        ("max_total_correction_deg", 0.1, (0.0, 0.0, 0.0), (0.2, -0.1, 0.3)),
    ],
)
@pytest.mark.slow
def test_a_correction_past_the_envelope_is_refused_before_sending(
    tmp_path: Path,
    bound: str,
    limit: float,
    drift_mm: tuple[float, float, float],
    drift_deg: tuple[float, float, float],
) -> None:
    other = (
        "max_total_correction_deg"
        if bound == "max_total_correction_mm"
        else "max_total_correction_mm"
    )
    cfg = fast_cfg(tmp=tmp_path, **{bound: limit, other: 1000.0 if other.endswith("mm") else 90.0})
    rt, target = drifted(cfg, d_mm=drift_mm, d_deg=drift_deg)
    with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
        res = run.reference(rt, target)
    assert res.status == RunStatus.Envelope, res.message
    assert bound in res.message and f"{limit:g}" in res.message
    assert "refused before sending" in res.message
    mm, deg = _distance(res.final_commanded, res.start_pose)
    assert (mm if bound.endswith("mm") else deg) <= limit
    for r in records(tmp_path / "run", CommandRecord):
        mm, deg = _distance(r.end, res.start_pose)
        assert (mm if bound.endswith("mm") else deg) <= limit
    end = records(tmp_path / "run", EndRecord)
    assert len(end) == 1 and end[0].status.label == "envelope"


@pytest.mark.slow
def test_the_default_envelope_lets_the_demo_drift_converge(tmp_path: Path) -> None:
    cfg = fast_cfg(tmp=tmp_path)
    assert cfg.procedure.max_total_correction_mm == 50.0
    assert cfg.procedure.max_total_correction_deg == 5.0
    rt, target = drifted(cfg)
    with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
        res = run.reference(rt, target)
    assert res.status == RunStatus.Converged, res.message


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("max_total_correction_mm = -1", r"procedure\.max_total_correction_mm: must be > 0"),
        ("max_total_correction_deg = 0", r"procedure\.max_total_correction_deg: must be > 0"),
        ("max_total_correction_deg = 400", r"procedure\.max_total_correction_deg: must be in"),
    ],
)
def test_a_bad_envelope_in_the_cell_file_is_one_config_error(
    tmp_path: Path, line: str, match: str
) -> None:
    text = HOMING.read_text()
    assert "[procedure]\n" in text
    p = tmp_path / "cell.toml"
    p.write_text(
        text.replace("[procedure]\n", f"[procedure]\n{line}\n", 1).replace(
            '"../robots/', f'"{ROOT}/examples/robots/'
        )
    )
    with pytest.raises(cr.ConfigError, match=match) as info:
        load_cell(p)
    assert "\n" not in str(info.value)
