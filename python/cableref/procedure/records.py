"""The run log's records: one frozen, typed class per event, and the one parser that reads them
back.

A record is written by :meth:`cableref.procedure.log.RunLog.write` and read back by
:func:`parse_record` (:func:`read_records` for a whole log); the reports, the live view and the
command line's progress consume these classes, not the JSON. ``dict[str, Any]`` remains only at
that boundary: :data:`JsonObject` marks the fields that are a JSON object of their own (a step,
the strategy's parameters, an error against the ground truth), and ``extra`` keeps the fields a
record carries beyond its class's (a newer writer's, a demo's additions), so that nothing read
is lost.

The parser is strict about the fields a class names (each present unless it has a default, and
of its type) and tolerant of a log as a whole: :func:`read_records` skips a torn last line, and
:func:`parse_record` on an older or a foreign record raises an ``InputError`` naming the event and
the field, which a reader of a damaged log may catch to show what is there.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, ClassVar, Self, TypeAlias

from cableref import _core
from cableref.base.errors import InputError
from cableref.base.files import read_input_bytes
from cableref.base.jsonsafe import plain_json
from cableref.procedure.correction import Step


class Event(StrEnum):
    """The events of a run log, in the order a demo writes them. A ``StrEnum``: a member equals
    its string, so records read back (plain strings) compare equal to the members."""

    # cableref.app.demo: the simulated cell and its ground truth
    DEMO = "demo"
    NETWORK = "network"  # the demo served over TCP/ADS and HTTP
    TARGET = "target"
    PERTURBED = "perturbed"
    # cableref.procedure.rog (through the demo or `cableref reference --estimate-rog`)
    ROG_ESTIMATE = "rog_estimate"
    # cableref.procedure.run: the look-and-move loop
    START = "start"
    MEASURE = "measure"
    COMMAND = "command"
    MOVED = "moved"
    DIVERGED = "diverged"
    RETURNED = "returned"
    RETURN_REFUSED = "return_refused"
    END = "end"
    # cableref.app.demo: the outcome against the ground truth
    SUMMARY = "summary"


#: A field that is a JSON object of its own (the JSON boundary).
JsonObject: TypeAlias = Mapping[str, Any]
#: Three (or six) numbers: a position, an Euler triplet, a pose.
Vec: TypeAlias = tuple[float, ...]
#: A 3 x 3 matrix, by rows.
Matrix: TypeAlias = tuple[tuple[float, ...], ...]


@dataclass(frozen=True, kw_only=True)
class Record:
    """What every record has: the clock's time when it was written (``t``, None without a
    clock) and the fields beyond its class's (``extra``)."""

    EVENT: ClassVar[Event]
    t: float | None = None
    extra: JsonObject = field(default_factory=dict, compare=False)

    @property
    def event(self) -> Event:
        return self.EVENT

    def to_json(self) -> dict[str, Any]:
        """The record as the log's line holds it: ``{"event": ..., "t": ..., fields...}``."""
        out: dict[str, Any] = {"event": self.EVENT.value}
        if self.t is not None:
            out["t"] = float(self.t)
        for f in dataclasses.fields(self):
            if f.name in ("t", "extra"):
                continue
            v = getattr(self, f.name)
            out[f.name] = v.label if isinstance(v, _core.RunStatus) else plain_json(v)
        for k, v in self.extra.items():
            out.setdefault(k, plain_json(v))
        return out

    @classmethod
    def from_json(cls, rec: Mapping[str, Any]) -> Self:
        """The record of one log line (its ``event`` already matched to this class)."""
        hints = _hints(cls)
        kw: dict[str, Any] = {}
        names = set()
        for f in dataclasses.fields(cls):
            names.add(f.name)
            if f.name == "extra":
                continue
            if f.name not in rec:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    raise InputError(f"run log: event {cls.EVENT.value!r} without {f.name}")
                continue
            try:
                kw[f.name] = _coerce(rec[f.name], hints[f.name])
            except (TypeError, ValueError) as exc:
                raise InputError(
                    f"run log: event {cls.EVENT.value!r}, field {f.name}: {exc}"
                ) from None
        kw["extra"] = {k: v for k, v in rec.items() if k not in names and k != "event"}
        return cls(**kw)


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """The resolved field types of a record class (computed once per class)."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TypeError(f"expected a number, got {v!r}")
    return float(v)


def _integer(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"expected an integer, got {v!r}")
    return v


def _boolean(v: Any) -> bool:
    if not isinstance(v, bool):
        raise TypeError(f"expected true or false, got {v!r}")
    return v


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise TypeError(f"expected a string, got {v!r}")
    return v


def _status(v: Any) -> _core.RunStatus:
    return _core.RunStatus.from_label(_string(v))


def _object(v: Any) -> Mapping[str, Any]:
    if not isinstance(v, dict):
        raise TypeError(f"expected an object, got {v!r}")
    return v


#: How a JSON value becomes each plain field type.
_PLAIN: dict[Any, Any] = {
    float: _number,
    int: _integer,
    bool: _boolean,
    str: _string,
    _core.RunStatus: _status,
    Mapping: _object,
    Any: lambda v: v,
}


def _coerce(v: Any, hint: Any) -> Any:
    """``v`` (as JSON read it) as the type ``hint`` names; TypeError when it is not one."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return _coerce_union(v, typing.get_args(hint))
    if origin is tuple:
        if not isinstance(v, list | tuple):
            raise TypeError(f"expected a list, got {v!r}")
        (inner, _) = typing.get_args(hint)
        return tuple(_coerce(x, inner) for x in v)
    convert = _PLAIN.get(origin if origin is not None else hint)
    if convert is None:  # pragma: no cover - a record class's own mistake
        raise TypeError(f"no conversion to {hint!r}")
    return convert(v)


def _coerce_union(v: Any, args: tuple[Any, ...]) -> Any:
    if v is None and type(None) in args:
        return None
    errors = []
    for a in args:
        if a is type(None):
            continue
        try:
            return _coerce(v, a)
        except (TypeError, ValueError) as exc:
            errors.append(str(exc))
    raise TypeError("; ".join(errors))


# ---- the records, in the order a demo writes them ---------------------------------------------


@dataclass(frozen=True, kw_only=True)
class DemoRecord(Record):
    """A demo on the simulated cell began (``cableref.app.demo``)."""

    EVENT = Event.DEMO
    scenario: str
    seed: int
    cell: str
    #: On the virtual clock.
    fast: bool


@dataclass(frozen=True, kw_only=True)
class NetworkRecord(Record):
    """The demo is served over TCP/ADS and HTTP (``SimCellServer.info()`` and the ADS mode)."""

    EVENT = Event.NETWORK
    ads_mode: str
    ams_net_id: str
    camera_url: str
    ip_address: str
    tcp_port: int


@dataclass(frozen=True, kw_only=True)
class TargetRecord(Record):
    """The target was recorded (a demo's, with the simulator's true pose)."""

    EVENT = Event.TARGET
    name: str
    c_m: Vec
    true_pose: Vec


@dataclass(frozen=True, kw_only=True)
class PerturbedRecord(Record):
    """A demo's drift was applied (the paper's eps_b)."""

    EVENT = Event.PERTURBED
    drift_mm: Vec
    drift_deg: Vec
    true_pose: Vec
    error_before: JsonObject


@dataclass(frozen=True, kw_only=True)
class RogEstimateRecord(Record):
    """R_og estimated from probe moves (``RogEstimate.to_dict()``; its other fields in
    ``extra``)."""

    EVENT = Event.ROG_ESTIMATE
    R_og: Matrix
    euler_deg: Vec
    spread_deg: float


@dataclass(frozen=True, kw_only=True)
class StartRecord(Record):
    """The loop began (``procedure.run``)."""

    EVENT = Event.START
    target: str
    commanded: Vec
    strategy: str
    #: The correction's thresholds and saturations (``CorrectionParams``).
    params: JsonObject

    @property
    def threshold_mm(self) -> float | None:
        return _finite(self.params.get("threshold_position_mm"))

    @property
    def threshold_deg(self) -> float | None:
        return _finite(self.params.get("threshold_angle_deg"))


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def describe_step(step: Mapping[str, Any] | None) -> str:
    """One line for a logged step (:meth:`Step.to_dict`), in the words of :meth:`Step.describe`.

    A step the procedure does not know (an older log, another program's) is listed field by
    field rather than misdescribed."""
    if not step:
        return ""
    try:
        return Step.from_dict(dict(step)).describe()
    except (InputError, KeyError, TypeError, ValueError, IndexError):
        pass
    extras = []
    for k, v in step.items():
        if k == "kind":
            continue
        if isinstance(v, float):
            extras.append(f"{k} {v:+.4g}")
        elif isinstance(v, list) and all(isinstance(x, int | float) for x in v):
            extras.append(f"{k} [" + ", ".join(f"{float(x):+.4g}" for x in v) + "]")
        elif isinstance(v, int | str):
            extras.append(f"{k} {v}")
    kind = str(step.get("kind", "?"))
    return kind + (" (" + ", ".join(extras) + ")" if extras else "")


@dataclass(frozen=True, kw_only=True)
class MeasureRecord(Record):
    """One measurement of the loop, its error (eqs. 6 to 9) and the step decided on it."""

    EVENT = Event.MEASURE
    iteration: int
    euler_et_deg: Vec
    dc_o_mm: Vec
    c_m: Vec
    euler_gp_deg: Vec
    std_mm: Vec
    std_deg: Vec
    n_frames: int
    #: The phase began (before any wait for fresh frames), the window's start and end.
    t_called: float
    t_start: float
    t_end: float
    step: JsonObject
    commanded: Vec
    #: settle_mode "still": how the window's start was found.
    settle: JsonObject | None = None

    @property
    def step_text(self) -> str:
        """The step in words (:func:`describe_step`)."""
        return describe_step(self.step)


@dataclass(frozen=True, kw_only=True)
class CommandRecord(Record):
    """A checked move sent (or, ``dry_run``, planned and not sent)."""

    EVENT = Event.COMMAND
    iteration: int
    start: Vec
    end: Vec
    duration_s: float
    step: JsonObject
    dry_run: bool = False
    describe: str | None = None

    @property
    def step_text(self) -> str:
        return describe_step(self.step)


@dataclass(frozen=True, kw_only=True)
class MovedRecord(Record):
    """A move done and settled. ``iteration``: the moves done, i.e. the measurement's + 1;
    ``t_move`` sent, ``t_moved`` the controller idle again, ``settled_at`` the settle's end."""

    EVENT = Event.MOVED
    iteration: int
    t_move: float
    t_moved: float
    duration_s: float
    settled_at: float


@dataclass(frozen=True, kw_only=True)
class DivergedRecord(Record):
    EVENT = Event.DIVERGED
    message: str


@dataclass(frozen=True, kw_only=True)
class ReturnedRecord(Record):
    """Returned to the start pose after a divergence."""

    EVENT = Event.RETURNED
    pose: Vec


@dataclass(frozen=True, kw_only=True)
class ReturnRefusedRecord(Record):
    EVENT = Event.RETURN_REFUSED
    message: str


@dataclass(frozen=True, kw_only=True)
class EndRecord(Record):
    """How the run ended (``ReferenceResult``): every way a run ends writes one."""

    EVENT = Event.END
    halt: str
    status: _core.RunStatus
    converged: bool
    iterations: int
    message: str
    start_pose: Vec
    final_commanded: Vec
    elapsed_s: float
    #: ``{"euler_et_deg": [...], "dc_o_mm": [...]}`` of the last measurement (empty without one).
    final_error: JsonObject
    dry_run: bool = False
    moves_sent: int | None = None
    planned: JsonObject | None = None
    learned_rog_error_deg: float | None = None
    #: Outside the loop: what the run was doing (``rog_estimate``, ``perturb``...).
    phase: str = ""
    #: An exception ended the run: its text alone, without the phase and the class that
    #: ``message`` starts with.
    error: str | None = None


@dataclass(frozen=True, kw_only=True)
class SummaryRecord(Record):
    """A demo's outcome against the ground truth (its other fields in ``extra``)."""

    EVENT = Event.SUMMARY
    scenario: str
    strategy: str
    converged: bool
    status: str
    iterations: int
    sim_time_s: float
    run_dir: str
    seed: int
    error_before: JsonObject
    error_after: JsonObject
    rog_error_deg: Vec
    message: str


#: The record class of each event.
RECORD_TYPES: Mapping[Event, type[Record]] = {
    cls.EVENT: cls
    for cls in (
        DemoRecord,
        NetworkRecord,
        TargetRecord,
        PerturbedRecord,
        RogEstimateRecord,
        StartRecord,
        MeasureRecord,
        CommandRecord,
        MovedRecord,
        DivergedRecord,
        ReturnedRecord,
        ReturnRefusedRecord,
        EndRecord,
        SummaryRecord,
    )
}


def parse_record(rec: Mapping[str, Any]) -> Record:
    """The typed record of one log line; an InputError naming the event and the field when it
    is not one (an unknown event, a missing or mistyped field)."""
    if not isinstance(rec, Mapping):
        raise InputError(f"run log: a record is a JSON object, got {rec!r}")
    ev = rec.get("event")
    try:
        cls = RECORD_TYPES[Event(str(ev))]
    except ValueError:
        known = ", ".join(e.value for e in Event)
        raise InputError(f"run log: unknown event {ev!r} (known: {known})") from None
    return cls.from_json(rec)


@dataclass(frozen=True)
class Unreadable:
    """A line of a log that is no record of this version (skipped by readers, kept for a
    report's note): its line number, and why."""

    line: int
    reason: str


#: The largest run log read (a long run's log is a few MB): a bound, not a limit of real runs.
MAX_LOG_BYTES = 512_000_000


def read_log_lines(path: str | Path) -> list[str | Unreadable]:
    """The lines of a run log, through the checked file entry (a regular file, at most
    :data:`MAX_LOG_BYTES`); a line that is not UTF-8 is an :class:`Unreadable` naming the
    decoding error (a line number of 0: :func:`iter_log` numbers it), not the whole log lost."""
    data = read_input_bytes(path, "run log", max_bytes=MAX_LOG_BYTES, error=InputError)
    out: list[str | Unreadable] = []
    for raw in data.split(b"\n"):
        try:
            out.append(raw.decode("utf-8"))
        except UnicodeDecodeError as exc:
            out.append(Unreadable(0, f"not UTF-8 text ({exc.reason} at byte {exc.start})"))
    if out and out[-1] == "":
        out.pop()
    return out


def iter_log(path: str | Path) -> Iterator[Record | Unreadable]:
    """Every line of a run log, as a record or as why it is none (a torn line from a crash
    mid-write, an older log's record)."""
    for i, line in enumerate(read_log_lines(path), start=1):
        if isinstance(line, Unreadable):
            yield Unreadable(i, line.reason)
            continue
        if not line.strip():
            continue
        try:
            raw = json.loads(line)
        except json.JSONDecodeError as exc:
            yield Unreadable(i, f"not JSON ({exc.msg})")
            continue
        except RecursionError:
            yield Unreadable(i, "not JSON (nested too deeply)")
            continue
        try:
            yield parse_record(raw)
        except InputError as exc:
            yield Unreadable(i, str(exc))
        except RecursionError:
            yield Unreadable(i, "nested too deeply")


def read_records(path: str | Path) -> list[Record]:
    """The records of a run log, skipping what is none (see :func:`iter_log`)."""
    return [r for r in iter_log(path) if isinstance(r, Record)]


__all__ = [
    "RECORD_TYPES",
    "CommandRecord",
    "DemoRecord",
    "DivergedRecord",
    "EndRecord",
    "Event",
    "JsonObject",
    "Matrix",
    "MeasureRecord",
    "MovedRecord",
    "NetworkRecord",
    "PerturbedRecord",
    "Record",
    "ReturnRefusedRecord",
    "ReturnedRecord",
    "RogEstimateRecord",
    "StartRecord",
    "SummaryRecord",
    "TargetRecord",
    "Unreadable",
    "Vec",
    "describe_step",
    "iter_log",
    "parse_record",
    "read_records",
]
