"""One case of a study: its payload (what a worker is sent, JSON), the case's cell file and demo
options built from it, the simulated run, and the row it gives.

A case is deterministic: the virtual clock, the case's own seed (``[sim] seed``), nothing read
from the wall clock into the outcome; only ``wall_s`` and ``worker`` say where and how long it ran.
"""

from __future__ import annotations

import json
import math
import os
import socket
import tempfile
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from cableref.app.cell import default_cell, load_cell
from cableref.app.demo import DemoOptions, Sensing, eq16_norms, run_demo
from cableref.app.study.spec import Case, StudySpec, Value, axis_target, jsonable
from cableref.base.errors import ConfigError
from cableref.base.files import loads_toml, read_input_text

#: Keys of a cell file that name another file, relative to the cell's folder.
_PATH_KEYS = (("robot",), ("camera", "intrinsics"))


def package_version() -> str:
    try:
        return version("cableref")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree only
        return "unknown"


def cell_path(cell: str) -> Path:
    """A built-in cell's name (``homing``) or a path."""
    return Path(cell) if cell.endswith(".toml") else default_cell(cell)


def payload(spec: StudySpec, case: Case) -> dict[str, Any]:
    """What a worker is sent for ``case``: everything it needs, as JSON, without the spec."""
    return {
        "case_id": case.case_id,
        "case": case.index,
        "replicate": case.replicate,
        "seed": case.seed,
        "values": {k: jsonable(v) for k, v in case.values.items()},
        "cell": spec.cell,
        "scenario": spec.scenario,
        "sensor": spec.sensor,
        "surrogate": spec.surrogate,
    }


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ConfigError(f"cell: cannot write {v!r} as TOML")


def dump_toml(raw: dict[str, Any]) -> str:
    """A parsed cell file as TOML again (top-level keys, then one table per section)."""
    lines = [
        f"{json.dumps(k)} = {_toml_value(v)}" for k, v in raw.items() if not isinstance(v, dict)
    ]
    for k, v in raw.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def case_cell(cell: str, values: dict[str, Value]) -> tuple[str, dict[str, Any]]:
    """The case's cell file (TOML text: the base cell with the axes that are cell keys set, its
    file paths made absolute) and the demo options the other axes give."""
    base = cell_path(cell)
    raw = loads_toml(read_input_text(base, "cell file"), str(base))
    for keys in _PATH_KEYS:
        table = raw
        for k in keys[:-1]:
            table = table.get(k, {}) if isinstance(table, dict) else {}
        if isinstance(table, dict) and isinstance(table.get(keys[-1]), str):
            table[keys[-1]] = str((base.parent / table[keys[-1]]).resolve())
    demo: dict[str, Any] = {}
    for name, v in values.items():
        kind, where = axis_target(name)
        if kind == "demo":
            demo[where] = v
            continue
        section, _, key = where.partition(".")
        table = raw.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"axes.{name}: [{section}] of {base} is not a table")
        table[key] = jsonable(v)
    return dump_toml(raw), demo


def check_case(spec: StudySpec, case: Case, scratch: Path) -> None:
    """Build ``case``'s cell and demo options as a worker would, without running it: a bad axis
    value (a cell key the cell does not have, a value out of its bounds) is a ConfigError naming
    it before any case runs."""
    text, demo = case_cell(spec.cell, case.values)
    f = scratch / f"check-{case.case_id}.toml"
    f.write_text(text)
    try:
        load_cell(f, camera_preset=demo.get("camera_preset"))
        DemoOptions(scenario=spec.scenario, cell_file=f, seed=case.seed, **demo)
    except ConfigError as exc:
        raise ConfigError(f"case {case.index} ({_label(case.values)}): {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"case {case.index}: {exc}") from None


def _label(values: dict[str, Value]) -> str:
    return ", ".join(f"{k}={jsonable(v)}" for k, v in values.items())


def _sensing(p: dict[str, Any]) -> Sensing | None:
    if p["sensor"] != "surrogate":
        return None
    from cableref.app.study.surrogate import SurrogateModel, load_model

    model: SurrogateModel = load_model(p["surrogate"])
    return model.sensing(seed=int(p["seed"]))


def run_case(p: dict[str, Any]) -> dict[str, Any]:
    """Run one case (its payload) and return its row: the identity, the outcome, the version.
    An error inside the run (a ``CablerefError``, any exception) is the row of status
    ``error`` with its message; the study goes on."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "case_id": p["case_id"],
        "case": p["case"],
        "replicate": p["replicate"],
        "seed": p["seed"],
        **p["values"],
        "sensor": p["sensor"],
        "cell": p["cell"],
        "version": package_version(),
    }
    try:
        text, demo = case_cell(p["cell"], {k: _value(v) for k, v in p["values"].items()})
        with tempfile.TemporaryDirectory(prefix="cableref-case-") as tmp:
            cell_file = Path(tmp) / "cell.toml"
            cell_file.write_text(text)
            opts = DemoOptions(
                scenario=p["scenario"],
                cell_file=cell_file,
                seed=p["seed"],
                out=Path(tmp) / "run",
                **demo,
            )
            summary = run_demo(opts, report=False, sensing=_sensing(p))
        row.update(outcome(summary))
    except Exception as exc:  # noqa: BLE001 (a case's failure is its row)
        row.update(status="error", converged=False, error=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - t0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


def _value(v: Any) -> Value:
    if isinstance(v, list):
        return tuple(_value(x) for x in v)  # type: ignore[return-value]
    return v  # type: ignore[no-any-return]


def outcome(s: dict[str, Any]) -> dict[str, Any]:
    """The outcome columns of a demo's summary: how it ended, the true errors before and after
    (eq. 16's norms: position mm, the largest angle deg), the measured one, the time."""
    b_mm, b_deg = eq16_norms(s["error_before"])
    a_mm, a_deg = eq16_norms(s["error_after"])
    fe = s.get("final_error") or {}
    m_mm = math.hypot(*fe["dc_o_mm"]) if fe.get("dc_o_mm") else None
    m_deg = max(abs(x) for x in fe["euler_et_deg"]) if fe.get("euler_et_deg") else None
    return {
        "status": s["status"],
        "converged": bool(s["converged"]),
        "iterations": int(s["iterations"]),
        "moves": int(s.get("moves_sent", 0)),
        "error_before_mm": b_mm,
        "error_before_deg": b_deg,
        "final_error_mm": a_mm,
        "final_error_deg": a_deg,
        "final_position_mm": [float(x) for x in s["error_after"]["position_mm"]],
        "final_orientation_deg": [float(x) for x in s["error_after"]["orientation_deg"]],
        "measured_error_mm": m_mm,
        "measured_error_deg": m_deg,
        "sim_time_s": float(s["sim_time_s"]),
        "rog_estimate_error_deg": s.get("rog_estimate_error_deg"),
        "message": s.get("message"),
        "error": None,
    }


__all__ = ["case_cell", "check_case", "dump_toml", "outcome", "payload", "run_case"]
