"""The run log's records (one typed class per ``Event``, one parser), the JSON sanitiser, and
the logged step read back as a ``Step``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from _procedure_common import HOMING
from cableref.base.errors import InputError
from cableref.base.jsonsafe import plain_json
from cableref.procedure.correction import Step
from cableref.procedure.log import Event, RunLog, read_log
from cableref.procedure.records import (
    RECORD_TYPES,
    EndRecord,
    MeasureRecord,
    MovedRecord,
    ReturnedRecord,
    Unreadable,
    iter_log,
    parse_record,
    read_records,
)
from cableref.procedure.run import RunStatus
from cableref.reports import describe_step


def test_every_event_has_its_record_class() -> None:
    assert set(RECORD_TYPES) == set(Event)
    assert all(cls.EVENT is ev for ev, cls in RECORD_TYPES.items())
    assert Event.MEASURE == "measure" and Event("return_refused") is Event.RETURN_REFUSED


@pytest.mark.slow
def test_a_simulated_run_logs_by_the_schema(tmp_path: Path) -> None:
    from cableref.app.demo import DemoOptions, run_demo

    # a small drift keeps it short: the demo's events around one or two corrections, with the
    # R_og estimate's probe moves before them
    run_demo(
        DemoOptions(
            "homing",
            cell_file=HOMING,
            seed=3,
            out=tmp_path,
            drift_mm=[0, 0, 0.5],
            drift_deg=[0, 0, 0.02],
            estimate_rog=True,
        )
    )
    lines = list(iter_log(tmp_path / "log.jsonl"))
    assert not [x for x in lines if isinstance(x, Unreadable)]  # every line is a record
    events = [r.event for r in lines if not isinstance(r, Unreadable)]
    expected = {Event.DEMO, Event.TARGET, Event.PERTURBED, Event.ROG_ESTIMATE, Event.START}
    expected |= {Event.MEASURE, Event.COMMAND, Event.MOVED, Event.END, Event.SUMMARY}
    assert expected <= set(events)
    assert events[0] is Event.DEMO and events[-1] is Event.SUMMARY
    recs = read_records(tmp_path / "log.jsonl")
    measures = [r for r in recs if isinstance(r, MeasureRecord)]
    end = next(r for r in recs if isinstance(r, EndRecord))
    assert end.status == RunStatus.Converged and end.converged and end.halt == "not_needed"
    assert measures[-1].step["kind"] == "converged" and len(measures[0].dc_o_mm) == 3
    assert measures[0].step_text != "" and measures[0].t_start <= measures[0].t_end
    # what a record holds is what its line says, back and forth
    raw = read_log(tmp_path / "log.jsonl")
    assert [r.to_json() for r in recs] == raw


def test_the_log_refuses_a_wrong_record(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    with RunLog(path, fsync=False) as log:
        with pytest.raises(InputError, match="unknown event 'mesure'"):
            log.write("mesure", message="typo")
        with pytest.raises(InputError, match="'moved' without t_move"):
            log.write(Event.MOVED, iteration=1, duration_s=0.5)
        with pytest.raises(InputError, match="'moved', field iteration: expected an integer"):
            log.write(Event.MOVED, iteration="1", t_move=0, t_moved=1, duration_s=1, settled_at=2)
        with pytest.raises(InputError, match="'end', field status: unknown run status"):
            parse_record({"event": "end", "status": "done"} | _END)
        # a plain string equal to an event is accepted, extra fields are kept in ``extra``
        log.write("diverged", message="grew 3 times", growing=3)
        log.write(ReturnedRecord(pose=tuple(np.zeros(6))))
        log.write(MovedRecord(iteration=1, t_move=0.0, t_moved=1.0, duration_s=1, settled_at=2.0))
    recs = read_log(path)
    assert [r["event"] for r in recs] == ["diverged", "returned", "moved"]  # nothing refused
    assert [r.to_json() for r in log.records] == recs and recs[1]["pose"] == [0.0] * 6
    assert read_records(path) == log.records and log.records[0].extra == {"growing": 3}
    with pytest.raises(InputError, match="without pose"):
        parse_record({"event": "returned", "t": 1.0})


_END = {
    "halt": "not_needed",
    "converged": False,
    "iterations": 0,
    "message": "",
    "start_pose": [0.0] * 6,
    "final_commanded": [0.0] * 6,
    "elapsed_s": 0.0,
    "final_error": {},
}


def test_a_damaged_log_reads_as_far_as_it_goes(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    good = {"event": "end", "status": "halted", "t": 3.5} | _END
    path.write_text(
        json.dumps({"event": "returned", "pose": [0.0] * 6})
        + "\n"
        + json.dumps({"event": "teleported"})
        + "\n"
        + json.dumps(good)
        + "\n"
        + '{"event": "moved", "itera',
        encoding="utf-8",
    )
    lines = list(iter_log(path))
    assert [type(x).__name__ for x in lines] == [
        "ReturnedRecord",
        "Unreadable",
        "EndRecord",
        "Unreadable",
    ]
    assert isinstance(lines[1], Unreadable) and "unknown event 'teleported'" in lines[1].reason
    assert isinstance(lines[3], Unreadable) and lines[3].line == 4
    end = read_records(path)[-1]
    assert isinstance(end, EndRecord) and end.status == RunStatus.Halted and end.t == 3.5


def test_plain_json() -> None:
    v = {
        "a": np.arange(3),
        "b": (np.float64(1.5), np.int64(2), np.bool_(True)),
        "p": Path("/x/y"),
        1: [math.nan, np.array([math.inf])],
    }
    out = plain_json(v)
    assert out["a"] == [0, 1, 2] and out["b"] == [1.5, 2, True] and out["p"] == "/x/y"
    assert type(out["b"][0]) is float and type(out["b"][1]) is int
    assert math.isnan(out["1"][0])  # the log keeps NaN, and json.dumps refuses it there
    with pytest.raises(ValueError):
        json.dumps(out, allow_nan=False)
    assert plain_json(v, nonfinite_to_none=True)["1"] == [None, [None]]  # the reports' null


def test_logged_step_is_described_by_step() -> None:
    steps = [
        Step("rotate", axis=1, angle_rad=math.radians(-0.15)),
        Step("translate", delta_m=(0.00104, -0.0012, 0.0046)),
        Step("twist", delta_m=(0.001, 0.0, 0.0), rotvec_rad=(0.0, 0.002, -0.001)),
        Step("converged"),
    ]
    for s in steps:
        logged = json.loads(json.dumps(s.to_dict()))
        back = Step.from_dict(logged)
        assert back.kind == s.kind and back.axis == s.axis
        np.testing.assert_allclose(back.delta_m, s.delta_m, rtol=1e-12)
        np.testing.assert_allclose(back.rotvec_rad, s.rotvec_rad, rtol=1e-12)
        assert describe_step(logged) == s.describe()
    # an older log's rotate without rotvec_deg; a kind the procedure does not know
    assert describe_step({"kind": "rotate", "axis": 0, "angle_deg": -0.4}) == (
        "rotate -0.4000 deg about x_O"
    )
    assert describe_step({"kind": "hop", "gain": 0.5}) == "hop (gain +0.5)"
    with pytest.raises(InputError):
        Step.from_dict({"kind": "rotate", "axis": 3})
