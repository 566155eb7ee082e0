"""Every way a referencing run ends halts the controller and writes the log's end record: here
the exceptions from inside the loop (a lost PLC link, Ctrl-C, a bug), on the simulated cell."""

from __future__ import annotations

from pathlib import Path

import pytest

from _procedure_common import drifted, fast_cfg
from cableref.app.workflow import referencing_run
from cableref.base.errors import PlcError
from cableref.procedure.log import Event, read_log
from cableref.robot.trajectory import Trajectory


class FailingMoves:
    """The simulated controller, whose ``move_along`` raises ``exc`` on the ``after``-th move;
    it counts the halts it gets."""

    def __init__(self, inner: object, exc: BaseException, after: int = 1) -> None:
        self._inner = inner
        self._exc = exc
        self._after = after
        self.moves = 0
        self.halts = 0

    def __getattr__(self, name: str) -> object:
        return getattr(self._inner, name)

    def move_along(self, trajectory: Trajectory) -> None:
        self.moves += 1
        if self.moves >= self._after:
            raise self._exc
        self._inner.move_along(trajectory)  # type: ignore[attr-defined]

    def halt(self) -> str:
        self.halts += 1
        return self._inner.halt()  # type: ignore[attr-defined, no-any-return]


@pytest.mark.parametrize(
    ("exc", "status"),
    [
        (PlcError("writing a command: the PLC went away"), "link_lost"),
        (KeyboardInterrupt(), "interrupted"),
        (RuntimeError("a bug"), "error"),
    ],
)
def test_an_exception_in_the_loop_halts_and_writes_the_end_record(
    tmp_path: Path, exc: BaseException, status: str
) -> None:
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    failing = FailingMoves(rt.controller, exc, after=2)
    rt.controller = failing  # type: ignore[assignment]
    with pytest.raises(type(exc)), referencing_run(tmp_path / "run", rt.clock) as run:
        run.reference(rt, target)
    assert failing.moves == 2 and failing.halts == 1
    records = read_log(tmp_path / "run" / "log.jsonl")
    end = [r for r in records if r["event"] == Event.END]
    assert len(end) == 1 and end[0]["status"] == status
    assert end[0]["iterations"] == 1  # the first move ran, the second failed
    assert type(exc).__name__ in end[0]["message"]
    # and the report of the failed run was still written
    assert (tmp_path / "run" / "report.html").exists()
