"""Reports a person reads: a run's convergence plot (the paper's Fig. 8), ``summary.json`` and a
self-contained ``report.html``; and eq. (16) (mean +- std of the error before and after against
the ground truth) over several demo runs.

Everything is read back from the run's ``log.jsonl`` (see :mod:`cableref.procedure.run` for the
events), so a report can be rendered again at any time (``cableref report RUN_DIR``). Runs that
were not demos have no ground truth ("demo", "target", "perturbed", "summary" events): their
reports have no eq. (16) section.

Units: the log and the reports use mm and degrees, as the paper does.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cableref.base.errors import InputError
from cableref.base.files import atomic_write_bytes
from cableref.procedure.log import read_log

LOG_NAME = "log.jsonl"
PNG_NAME = "convergence.png"
SUMMARY_NAME = "summary.json"
HTML_NAME = "report.html"

#: The six components of an eq. (16) vector: name and unit.
COMPONENTS: tuple[tuple[str, str], ...] = (
    ("x", "mm"),
    ("y", "mm"),
    ("z", "mm"),
    ("a", "deg"),
    ("b", "deg"),
    ("c", "deg"),
)

#: The paper's eq. (16): homing on IPAnema 3, judged with a laser tracker (mean, std).
PAPER_EQ16: dict[str, dict[str, list[float]]] = {
    "error_before": {
        "mean": [0.445, -1.195, -9.890, -0.2021, 0.1304, 0.3084],
        "std": [1.790, 0.450, 8.854, 0.2988, 0.1169, 0.3490],
    },
    "error_after": {
        "mean": [0.229, -0.270, -0.176, 0.0055, 0.0020, 0.0181],
        "std": [0.107, 0.022, 0.136, 0.0105, 0.0208, 0.0122],
    },
}

_DEFAULT_THRESHOLD_MM = 0.1
_DEFAULT_THRESHOLD_DEG = 0.01


# --------------------------------------------------------------------------------------------
# Reading a run
# --------------------------------------------------------------------------------------------


@dataclass
class RunData:
    """The events of one run, sorted by kind."""

    run_dir: Path
    records: list[dict[str, Any]]
    demo: dict[str, Any] | None = None
    target: dict[str, Any] | None = None
    perturbed: dict[str, Any] | None = None
    start: dict[str, Any] | None = None
    end: dict[str, Any] | None = None
    summary: dict[str, Any] | None = None
    measures: list[dict[str, Any]] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)
    moves: list[dict[str, Any]] = field(default_factory=list)
    incidents: list[dict[str, Any]] = field(default_factory=list)  # diverged, returned, ...

    @property
    def t0(self) -> float:
        """Time origin of the plot and tables: the start of the procedure."""
        if self.start is not None and "t" in self.start:
            return float(self.start["t"])
        if self.measures:
            return float(self.measures[0].get("t_start", self.measures[0].get("t", 0.0)))
        return 0.0

    @property
    def params(self) -> dict[str, Any]:
        p = self.start.get("params") if self.start is not None else None
        return dict(p) if isinstance(p, dict) else {}

    @property
    def threshold_mm(self) -> float:
        return float(self.params.get("threshold_position_mm", _DEFAULT_THRESHOLD_MM))

    @property
    def threshold_deg(self) -> float:
        return float(self.params.get("threshold_angle_deg", _DEFAULT_THRESHOLD_DEG))

    @property
    def ground_truth(self) -> dict[str, Any] | None:
        """``{"error_before", "error_after"}`` against the simulator's truth, when known."""
        if self.summary is not None and "error_before" in self.summary:
            return {
                "error_before": self.summary["error_before"],
                "error_after": self.summary.get("error_after"),
            }
        if self.perturbed is not None and "error_before" in self.perturbed:
            return {"error_before": self.perturbed["error_before"], "error_after": None}
        return None

    @property
    def simulated(self) -> bool:
        """A demo on the virtual clock (a demo served over the network runs on the wall clock)."""
        network = any(r["event"] == "network" for r in self.incidents)
        return self.demo is not None and bool(self.demo.get("fast", False)) and not network


def load_run(run_dir: str | Path) -> RunData:
    """Read ``RUN_DIR/log.jsonl``; a missing directory, log or an empty log is a CablerefError."""
    d = Path(run_dir)
    if not d.exists():
        raise InputError(f"RUN_DIR: {d} does not exist")
    if not d.is_dir():
        raise InputError(f"RUN_DIR: {d} is not a directory")
    log_path = d / LOG_NAME
    if not log_path.is_file():
        raise InputError(f"RUN_DIR: no {LOG_NAME} in {d} (not a run directory)")
    records = [r for r in read_log(log_path) if isinstance(r, dict) and "event" in r]
    if not records:
        raise InputError(f"RUN_DIR: {log_path} has no records (empty run log)")
    run = RunData(run_dir=d, records=records)
    single = {"demo", "target", "perturbed", "start", "end", "summary"}
    for r in records:
        ev = r["event"]
        if ev in single:
            setattr(run, ev, r)  # the last one wins
        elif ev == "measure":
            run.measures.append(r)
        elif ev == "command":
            run.commands.append(r)
        elif ev == "moved":
            run.moves.append(r)
        else:
            run.incidents.append(r)
    return run


def _vec(r: Mapping[str, Any], key: str) -> list[float]:
    v = r.get(key)
    if not isinstance(v, list | tuple) or len(v) != 3:
        return [math.nan] * 3
    return [float(x) for x in v]


def _motion_phases(run: RunData) -> list[tuple[float, float]]:
    """Absolute (start, end) of each motion: from the moved events (or, failing those, from the
    command events)."""
    phases = []
    for m in run.moves:
        if "t_move" in m and "duration_s" in m:
            t = float(m["t_move"])
            phases.append((t, t + float(m["duration_s"])))
    if not phases:
        for c in run.commands:
            if "t" in c and "duration_s" in c:
                t = float(c["t"])
                phases.append((t, t + float(c["duration_s"])))
    return phases


def describe_step(step: Mapping[str, Any] | None) -> str:
    """One line for a logged step (``{kind, axis, angle_deg, delta_mm}``, or another strategy's)."""
    if not step:
        return ""
    kind = str(step.get("kind", "?"))
    w = step.get("rotvec_deg")
    n = math.sqrt(sum(float(v) ** 2 for v in w)) if isinstance(w, list) and len(w) == 3 else 0.0
    about = ""
    if n > 0 and isinstance(w, list):
        about = f"{n:.4f} deg about [" + ", ".join(f"{float(v) / n:+.3f}" for v in w) + "]"
    if kind == "twist":
        d = step.get("delta_mm", [])
        return "twist [" + ", ".join(f"{float(v):+.3f}" for v in d) + f"] mm, {about or '0 deg'}"
    if kind == "rotate" and about:
        return f"rotate {about}"
    if kind == "rotate":
        axis = step.get("axis")
        name = "xyz"[axis] if isinstance(axis, int) and 0 <= axis < 3 else str(axis)
        return f"rotate {float(step.get('angle_deg', 0.0)):+.4f} deg about {name}_O"
    if kind == "translate":
        d = step.get("delta_mm", [])
        return "translate [" + ", ".join(f"{float(v):+.3f}" for v in d) + "] mm"
    if kind == "converged":
        return "converged"
    extras = []
    for k, v in step.items():
        if k in ("kind",):
            continue
        if isinstance(v, float):
            extras.append(f"{k} {v:+.4g}")
        elif isinstance(v, list) and all(isinstance(x, int | float) for x in v):
            extras.append(f"{k} [" + ", ".join(f"{float(x):+.4g}" for x in v) + "]")
        elif isinstance(v, int | str):
            extras.append(f"{k} {v}")
    return kind + (" (" + ", ".join(extras) + ")" if extras else "")


def iteration_rows(run: RunData) -> list[dict[str, Any]]:
    """The per-iteration table: one row per measurement, with the motion that followed it."""
    t0 = run.t0
    cmd_by_it = {c.get("iteration"): c for c in run.commands}
    moved_by_it = {m.get("iteration"): m for m in run.moves}
    rows = []
    for m in run.measures:
        it = m.get("iteration")
        t_end = float(m.get("t_end", m.get("t", t0)))
        row: dict[str, Any] = {
            "iteration": it,
            "t_s": t_end - t0,
            "t_start": m.get("t_start"),
            "t_end": m.get("t_end"),
            "euler_et_deg": _vec(m, "euler_et_deg"),
            "dc_o_mm": _vec(m, "dc_o_mm"),
            "step": m.get("step"),
            "step_text": describe_step(m.get("step")),
            "n_frames": m.get("n_frames"),
            "std_mm": m.get("std_mm"),
            "std_deg": m.get("std_deg"),
            "commanded": m.get("commanded"),
        }
        cmd = cmd_by_it.get(it)
        # run.py logs "moved" with the count of moves done, i.e. iteration + 1.
        moved = moved_by_it.get(it + 1) if isinstance(it, int) else None
        if moved is not None:
            row["move"] = {
                "duration_s": moved.get("duration_s"),
                "t_move": moved.get("t_move"),
                "settled_at": moved.get("settled_at"),
            }
        elif cmd is not None:  # commanded, but the log has no "moved" (a crash mid-move)
            row["move"] = {"duration_s": cmd.get("duration_s"), "t_move": cmd.get("t")}
        else:
            row["move"] = None
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def _jsonable(v: Any) -> Any:
    """Replace non-finite floats by None (JSON has no NaN)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.floating | np.integer):
        return _jsonable(v.item())
    return v


def build_summary(run: RunData, files: Mapping[str, Path] | None = None) -> dict[str, Any]:
    """The content of ``summary.json``."""
    end = run.end or {}
    s = run.summary or {}
    return _jsonable(
        {
            "run_dir": str(run.run_dir),
            "generated_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "status": end.get("status", s.get("status", "incomplete")),
            "converged": bool(end.get("converged", s.get("converged", False))),
            "iterations": end.get("iterations", s.get("iterations")),
            "message": end.get("message", s.get("message", "the log has no end event")),
            "strategy": (run.start or {}).get("strategy", s.get("strategy")),
            "target": (run.start or {}).get("target"),
            "params": run.params,
            "demo": run.demo,
            "summary": run.summary,
            "end": run.end,
            "ground_truth": run.ground_truth,
            "incidents": run.incidents,
            "per_iteration": iteration_rows(run),
            "files": {k: str(p) for k, p in (files or {}).items()},
        }
    )


def write_report(run_dir: str | Path) -> dict[str, Path]:
    """Render the report of one run into its directory.

    Writes ``convergence.png``, ``summary.json`` and ``report.html`` (each atomically) and returns
    their paths under the keys ``convergence_png``, ``summary_json`` and ``report_html``. Raises a
    CablerefError when ``run_dir`` is not a run directory or its log is empty.
    """
    run = load_run(run_dir)
    d = run.run_dir
    files = {
        "convergence_png": d / PNG_NAME,
        "summary_json": d / SUMMARY_NAME,
        "report_html": d / HTML_NAME,
    }
    png = render_convergence_png(run)
    atomic_write_bytes(files["convergence_png"], png)
    summary = build_summary(run, files)
    atomic_write_bytes(
        files["summary_json"],
        (json.dumps(summary, indent=2, allow_nan=False) + "\n").encode("utf-8"),
    )
    atomic_write_bytes(files["report_html"], render_html(run, png, summary).encode("utf-8"))
    return files


# --------------------------------------------------------------------------------------------
# The convergence plot (paper Fig. 8)
# --------------------------------------------------------------------------------------------

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c")  # x / a, y / b, z / c


def render_convergence_png(run: RunData, dpi: int = 110) -> bytes:
    """Fig. 8: measured dc_O (mm) and Euler angles of E^T (deg) against the target (zero) over
    time; threshold bands, motion phases shaded, iterations marked. Returns PNG bytes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.ticker import FuncFormatter, SymmetricalLogLocator

    fig = Figure(figsize=(11.0, 7.6), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax_p, ax_o = fig.subplots(2, 1, sharex=True)
    t0 = run.t0
    rows = iteration_rows(run)
    phases = [(a - t0, b - t0) for a, b in _motion_phases(run)]

    panels = (
        (ax_p, "dc_o_mm", run.threshold_mm, "mm", "position error $\\{\\Delta c\\}_O$ [mm]", "xyz"),
        (ax_o, "euler_et_deg", run.threshold_deg, "deg", "Euler angles of $E^T$ [deg]", "abc"),
    )
    t_max = 0.0
    for r in rows:
        t_max = max(t_max, r["t_s"])
    for _, b in phases:
        t_max = max(t_max, b)
    if run.end is not None and "t" in run.end:
        t_max = max(t_max, float(run.end["t"]) - t0)
    t_max = t_max if t_max > 0 else 1.0

    for ax, key, thr, unit, ylabel, names in panels:
        for a, b in phases:
            ax.axvspan(a, b, color="#ffb000", alpha=0.28, lw=0, zorder=0)
        ax.axhspan(-thr, thr, color="#2ca02c", alpha=0.13, lw=0, zorder=0)
        for y in (-thr, thr):
            ax.axhline(y, color="#2ca02c", lw=0.8, ls="--", zorder=1)
        ax.axhline(0.0, color="black", lw=1.0, zorder=1)
        peak = thr
        for k in range(3):
            ts, te, vs = [], [], []
            for r in rows:
                v = r[key][k]
                if not math.isfinite(v):
                    continue
                t_end = r["t_s"]
                t_st = float(r["t_start"]) - t0 if r["t_start"] is not None else t_end
                ts.append(t_st)
                te.append(t_end)
                vs.append(v)
                peak = max(peak, abs(v))
            if not vs:
                continue
            # the measured value, held over its measurement window (thick) ...
            ax.hlines(vs, ts, te, color=_COLOURS[k], lw=3.0, zorder=3)
            # ... joined by thin lines that step during the motion between two windows
            cx, cy = _connector(ts, te, vs, phases)
            ax.plot(cx, cy, color=_COLOURS[k], lw=1.0, alpha=0.7, zorder=2)
            ax.plot(te, vs, "o", color=_COLOURS[k], ms=4.5, zorder=4)
        # Symmetric log scale: linear inside the threshold band, logarithmic outside, so that
        # millimetres and hundredths of a millimetre are both readable.
        ax.set_yscale("symlog", linthresh=thr, linscale=1.0)
        top = 10 ** math.ceil(math.log10(peak * 1.5))
        ax.set_ylim(-top, top)
        ax.yaxis.set_major_locator(SymmetricalLogLocator(base=10, linthresh=thr))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _p: f"{v:g}"))
        ax.set_ylabel(ylabel, fontsize=11)
        ax.grid(True, which="major", axis="both", alpha=0.3)
        ax.tick_params(labelsize=10)
        if not rows:
            ax.text(
                0.5, 0.5, "no measurements in this run", transform=ax.transAxes,
                ha="center", va="center", fontsize=12, color="grey",
            )  # fmt: skip
        handles: list[Any] = [
            Line2D([], [], color=_COLOURS[k], lw=2.5, marker="o", ms=4, label=f"{names[k]}")
            for k in range(3)
        ]
        handles += [
            Line2D([], [], color="black", lw=1.0, label="target (0)"),
            Patch(color="#2ca02c", alpha=0.25, label=f"threshold ±{thr:g} {unit}"),
            Patch(color="#ffb000", alpha=0.4, label="motion"),
        ]
        ax.legend(
            handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=10,
            frameon=False, borderaxespad=0.0,
        )  # fmt: skip
        for inc in run.incidents:
            if "t" in inc and inc["event"] in ("diverged", "returned", "return_refused"):
                ax.axvline(float(inc["t"]) - t0, color="#d62728", lw=1.2, ls=":")
                ax.text(
                    float(inc["t"]) - t0, 0.02, f" {inc['event']}", color="#d62728",
                    transform=ax.get_xaxis_transform(), fontsize=9, rotation=90, va="bottom",
                )  # fmt: skip

    ax_p.set_xlim(0.0, t_max * 1.02)
    clock = "simulated time" if run.simulated else "time"
    ax_o.set_xlabel(f"{clock} since the start of the procedure [s]", fontsize=11)
    if rows:
        sec = ax_p.secondary_xaxis("top")
        mids = [
            (float(r["t_start"]) - t0 + r["t_s"]) / 2 if r["t_start"] is not None else r["t_s"]
            for r in rows
        ]
        sec.set_xticks(mids, labels=[str(r["iteration"]) for r in rows])
        sec.set_xlabel("iteration (measurement windows: thick segments)", fontsize=10)
        sec.tick_params(labelsize=9)
    fig.suptitle(_title(run), fontsize=12.5)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _connector(
    ts: Sequence[float],
    te: Sequence[float],
    vs: Sequence[float],
    phases: Sequence[tuple[float, float]],
) -> tuple[list[float], list[float]]:
    """Polyline from the end of each measurement window to the start of the next, holding the
    value until the motion between them starts and reaching the new one when it ends."""
    xs, ys = [], []
    for i in range(len(vs) - 1):
        a, b = te[i], ts[i + 1]
        xs.append(a)
        ys.append(vs[i])
        inside = [p for p in phases if p[0] >= a - 1e-9 and p[1] <= b + 1e-9]
        if inside:
            xs += [inside[0][0], inside[-1][1]]
            ys += [vs[i], vs[i + 1]]
        xs.append(b)
        ys.append(vs[i + 1])
        xs.append(math.nan)  # break: the window itself is drawn thick
        ys.append(math.nan)
    return xs, ys


def _title(run: RunData) -> str:
    parts = []
    if run.demo is not None:
        parts.append(f"demo {run.demo.get('scenario', '?')}, seed {run.demo.get('seed', '?')}")
    if run.start is not None:
        parts.append(f"target {run.start.get('target', '?')!s}")
        parts.append(f"strategy {run.start.get('strategy', '?')!s}")
    head = "Convergence (paper Fig. 8): " + ", ".join(parts)
    if run.end is not None:
        return f"{head}\n{run.end.get('status', '?')}: {run.end.get('message', '')}"
    return f"{head}\n(the log has no end event: run incomplete)"


# --------------------------------------------------------------------------------------------
# HTML
# --------------------------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, Roboto, sans-serif; margin: 2em auto;
       max-width: 1200px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.25em; margin-top: 1.6em;
     border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums;
     font-family: ui-monospace, SFMono-Regular, Menlo, Consolas, monospace; }
td.ok { background: #e6f4e6; } .status { display: inline-block; padding: 0.2em 0.7em;
     border-radius: 0.3em; font-weight: bold; color: white; }
.status.good { background: #2a8a2a; } .status.bad { background: #c0392b; }
img { max-width: 100%; height: auto; border: 1px solid #ddd; }
.note { color: #666; font-size: 0.9em; } code { background: #f5f5f5; padding: 0 0.2em; }
"""


def _e(v: Any) -> str:
    return html.escape(str(v), quote=True)


def _num(v: Any, fmt: str, ok: bool = False) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return '<td class="num"></td>'
    cls = "num ok" if ok else "num"
    text = fmt.format(f) if math.isfinite(f) else "n/a"
    return f'<td class="{cls}">{_e(text)}</td>'


def _kv_table(items: Sequence[tuple[str, Any]]) -> str:
    rows = "".join(f"<tr><th>{_e(k)}</th><td>{_e(_fmt_value(v))}</td></tr>" for k, v in items)
    return f"<table>{rows}</table>"


def _fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return ", ".join(f"{k} = {_fmt_value(x)}" for k, x in v.items())
    if v is None:
        return ""
    return str(v)


def _flat(entry: Mapping[str, Any] | None) -> list[float] | None:
    """An error entry ``{position_mm [3], orientation_deg [3]}`` as a 6-vector."""
    if not entry:
        return None
    try:
        v = [float(x) for x in entry["position_mm"]] + [float(x) for x in entry["orientation_deg"]]
    except (KeyError, TypeError, ValueError):
        return None
    return v if len(v) == 6 else None


def _eq16_html(run: RunData) -> str:
    gt = run.ground_truth
    if gt is None:
        return (
            "<h2>Error against the ground truth (eq. 16)</h2><p class='note'>Not a demo run: "
            "no ground truth in the log.</p>"
        )
    before = _flat(gt.get("error_before"))
    after = _flat(gt.get("error_after"))
    thr = (run.threshold_mm, run.threshold_deg)
    # The paper's eq. (16) is for homing; next to another scenario it would mislead.
    paper = run.demo is None or run.demo.get("scenario") in (None, "homing")
    head = (
        "<tr><th></th><th>unit</th><th>&epsilon;<sub>b</sub> (before)</th>"
        "<th>&epsilon;<sub>a</sub> (after)</th><th>threshold</th>"
        + (
            "<th>paper &epsilon;<sub>b</sub></th><th>paper &epsilon;<sub>a</sub></th>"
            if paper
            else ""
        )
        + "</tr>"
    )
    body = []
    for i, (name, unit) in enumerate(COMPONENTS):
        fmt = "{:+.3f}" if i < 3 else "{:+.4f}"
        t = thr[0] if i < 3 else thr[1]
        b = before[i] if before else math.nan
        a = after[i] if after else math.nan
        row = (
            f"<tr><th>{name}</th><td>{unit}</td>{_num(b, fmt)}"
            f"{_num(a, fmt, ok=math.isfinite(a) and abs(a) < t)}<td class='num'>±{t:g}</td>"
        )
        if paper:
            for case in ("error_before", "error_after"):
                m, sd = _pm(PAPER_EQ16[case]["mean"][i], PAPER_EQ16[case]["std"][i], i, "±")
                row += f"<td class='num'>{_e(f'{float(m):+.{3 if i < 3 else 4}f} {sd}')}</td>"
        body.append(row + "</tr>")
    norms = []
    for label, v in (("before", before), ("after", after)):
        if v is not None:
            norms.append(
                f"{label}: |position| {np.linalg.norm(v[:3]):.3f} mm, "
                f"largest angle {max(abs(x) for x in v[3:]):.4f} deg"
            )
    note = (
        "The simulator's true platform pose against the true pose at the time the target was "
        "recorded (the paper measured it with a laser tracker). Position in mm, orientation "
        "(a, b, c) in degrees. Cells within the threshold are green."
    )
    if paper:
        note += " The paper's columns are mean ± std over its homing trials."
    return (
        f"<h2>Error against the ground truth (eq. 16)</h2><p class='note'>{_e(note)}</p>"
        f"<table>{head}{''.join(body)}</table><p>{_e('; '.join(norms))}</p>"
    )


def _iteration_table_html(rows: Sequence[Mapping[str, Any]], thr_mm: float, thr_deg: float) -> str:
    if not rows:
        return "<p class='note'>No measurements in this run.</p>"
    head = (
        "<tr><th rowspan=2>iteration</th><th rowspan=2>t [s]</th>"
        "<th colspan=3>Euler angles of E<sup>T</sup> [deg]</th>"
        "<th colspan=3>&Delta;c<sub>O</sub> [mm]</th><th rowspan=2>step taken</th>"
        "<th rowspan=2>move [s]</th><th rowspan=2>frames</th>"
        "<th colspan=2>spread (1&sigma;, max)</th></tr>"
        "<tr><th>a</th><th>b</th><th>c</th><th>x</th><th>y</th><th>z</th>"
        "<th>mm</th><th>deg</th></tr>"
    )
    body = []
    for r in rows:
        cells = [f"<td class='num'>{_e(r['iteration'])}</td>", _num(r["t_s"], "{:.2f}")]
        for v in r["euler_et_deg"]:
            cells.append(_num(v, "{:+.4f}", ok=math.isfinite(v) and abs(v) < thr_deg))
        for v in r["dc_o_mm"]:
            cells.append(_num(v, "{:+.3f}", ok=math.isfinite(v) and abs(v) < thr_mm))
        cells.append(f"<td>{_e(r['step_text'])}</td>")
        move = r.get("move") or {}
        cells.append(_num(move.get("duration_s"), "{:.3f}"))
        cells.append(
            f"<td class='num'>{_e(r['n_frames'] if r['n_frames'] is not None else '')}</td>"
        )
        for key, fmt in (("std_mm", "{:.4f}"), ("std_deg", "{:.5f}")):
            v = r.get(key)
            m = max((abs(float(x)) for x in v), default=math.nan) if isinstance(v, list) else None
            cells.append(_num(m, fmt))
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table>{head}{''.join(body)}</table>"


def render_html(run: RunData, png: bytes, summary: Mapping[str, Any]) -> str:
    """The self-contained report page (the PNG embedded as base64)."""
    status = str(summary.get("status", "incomplete"))
    good = bool(summary.get("converged"))
    b64 = base64.b64encode(png).decode("ascii")
    rows = summary.get("per_iteration", [])
    info: list[tuple[str, Any]] = [("run directory", str(run.run_dir))]
    if run.demo is not None:
        info += [
            ("demo scenario", run.demo.get("scenario")),
            ("seed", run.demo.get("seed")),
            ("cell", run.demo.get("cell")),
            ("clock", "virtual (simulated seconds)" if run.simulated else "wall clock"),
        ]
    if run.start is not None:
        info += [("target", run.start.get("target")), ("strategy", run.start.get("strategy"))]
    if run.end is not None:
        info += [
            ("status", run.end.get("status")),
            ("corrections (moves)", run.end.get("iterations")),
            ("procedure time [s]", run.end.get("elapsed_s")),
            ("message", run.end.get("message")),
        ]
    if run.summary is not None and "sim_time_s" in run.summary:
        info.append(("simulated time of the referencing [s]", run.summary["sim_time_s"]))

    params: list[tuple[str, Any]] = list(run.params.items())
    if run.summary is not None and "rog_error_deg" in run.summary:
        params.append(("R_og error of the cell config [deg] (sim)", run.summary["rog_error_deg"]))
    if run.perturbed is not None:
        params.append(("perturbation [mm]", run.perturbed.get("drift_mm")))
        params.append(("perturbation [deg]", run.perturbed.get("drift_deg")))
    if run.start is not None and "commanded" in run.start:
        params.append(("commanded pose at start [m, rad]", run.start["commanded"]))
    if run.end is not None and "final_commanded" in run.end:
        params.append(("commanded pose at end [m, rad]", run.end["final_commanded"]))

    incidents = ""
    if run.incidents:
        items = []
        for i in run.incidents:
            rest = {k: v for k, v in i.items() if k not in ("event", "t")}
            items.append(
                f"<li>t = {float(i.get('t', math.nan)) - run.t0:.2f} s: <b>{_e(i['event'])}</b> "
                f"{_e(i.get('message') or _fmt_value(rest))}</li>"
            )
        incidents = f"<h2>Other events</h2><ul>{''.join(items)}</ul>"

    title = "cableref run report"
    if run.demo is not None:
        title += f": demo {run.demo.get('scenario', '')} (seed {run.demo.get('seed', '')})"
    elif run.start is not None:
        title += f": target {run.start.get('target', '')}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_e(title)}</title><style>{_CSS}</style></head>
<body>
<h1>{_e(title)}</h1>
<p><span class="status {"good" if good else "bad"}">{_e(status)}</span>
{_e(summary.get("message", ""))}</p>
{_kv_table(info)}
<h2>Convergence (paper Fig. 8)</h2>
<p class="note">Measured relative pose error against the target (zero): position
&Delta;c<sub>O</sub> (mm) and the Euler angles of E<sup>T</sup> (deg). Thick segments: the
measurement windows (weighted moving average); shaded orange: motion phases; green band: the
convergence thresholds. The vertical axis is linear inside the band and logarithmic outside.</p>
<img alt="convergence plot" src="data:image/png;base64,{b64}">
{_eq16_html(run)}
<h2>Parameters</h2>
{_kv_table(params) if params else "<p class='note'>No parameters logged.</p>"}
<h2>Iterations</h2>
<p class="note">One row per measurement: t is the end of its window, since the start of the
procedure; the step is the correction commanded from it; spread is the largest standard deviation
of the filtered frames. Values within the threshold are green.</p>
{_iteration_table_html(rows, run.threshold_mm, run.threshold_deg)}
{incidents}
<p class="note">Generated by <code>cableref report</code> from {_e(LOG_NAME)} at
{_e(summary.get("generated_at", ""))}.</p>
</body></html>
"""


# --------------------------------------------------------------------------------------------
# Eq. (16) over several demo runs
# --------------------------------------------------------------------------------------------


def _mean_std(values: Sequence[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    std = float(a.std(ddof=1)) if a.size > 1 else 0.0
    return {"mean": float(a.mean()), "std": std}


def eq16_stats(summaries: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean and (sample, ddof = 1; 0 for one run) standard deviation over demo summaries.

    Returns ``{"n", "n_ground_truth", "converged", "scenario", "strategy", "error_before",
    "error_after", "iterations", "sim_time_s"}``, where ``error_before`` and ``error_after`` are
    ``{"mean": [6], "std": [6], "norm_of_mean_position_mm", "max_abs_mean_angle_deg"}`` (x, y, z
    in mm, a, b, c in deg; None when no summary has a ground truth) and ``iterations`` and
    ``sim_time_s`` are ``{"mean", "std"}``.
    """
    if not summaries:
        raise InputError("eq. (16): no summaries to average")
    out: dict[str, Any] = {"n": len(summaries)}
    scen = {str(s.get("scenario")) for s in summaries if s.get("scenario") is not None}
    strat = {str(s.get("strategy")) for s in summaries if s.get("strategy") is not None}
    out["scenario"] = ", ".join(sorted(scen)) or None
    out["strategy"] = ", ".join(sorted(strat)) or None
    out["converged"] = sum(bool(s.get("converged")) for s in summaries)
    pairs = [(_flat(s.get("error_before")), _flat(s.get("error_after"))) for s in summaries]
    for i, key in enumerate(("error_before", "error_after")):
        vecs = [p[i] for p in pairs if p[i] is not None]
        if not vecs:
            out[key] = None
            continue
        a = np.asarray(vecs, dtype=np.float64)
        mean = a.mean(axis=0)
        std = a.std(axis=0, ddof=1) if len(vecs) > 1 else np.zeros(6)
        out[key] = {
            "mean": mean.tolist(),
            "std": std.tolist(),
            "norm_of_mean_position_mm": float(np.linalg.norm(mean[:3])),
            "max_abs_mean_angle_deg": float(np.max(np.abs(mean[3:]))),
        }
    out["n_ground_truth"] = sum(1 for b, a in pairs if b is not None and a is not None)
    for key in ("iterations", "sim_time_s"):
        vals = [float(s[key]) for s in summaries if isinstance(s.get(key), int | float)]
        out[key] = _mean_std(vals) if vals else None
    return out


def _pm(mean: float, std: float, i: int, pm: str) -> tuple[str, str]:
    d = 3 if i < 3 else 4
    return f"{mean:.{d}f}", f"{pm} {std:.{d}f}"


def format_eq16(
    summaries: Sequence[Mapping[str, Any]], *, with_paper: bool = False, ascii_only: bool = False
) -> str:
    """Mean +- std of the error before and after, laid out like the paper's eq. (16): one 6-row
    column vector per case (x, y, z in mm; a, b, c in deg), then iterations, simulated time and
    the converged count. ``with_paper`` adds the paper's values; ``ascii_only`` avoids Unicode."""
    st = eq16_stats(summaries)
    pm = "+-" if ascii_only else "±"
    br = ("[", "|", "[", "]", "|", "]") if ascii_only else ("⎡", "⎢", "⎣", "⎤", "⎥", "⎦")
    cases: list[tuple[str, dict[str, Any] | None]] = [
        ("eps_b (before)", st["error_before"]),
        ("eps_a (after)", st["error_after"]),
    ]
    if with_paper:
        cases += [
            ("paper eps_b", PAPER_EQ16["error_before"]),
            ("paper eps_a", PAPER_EQ16["error_after"]),
        ]
    labels = [f"{n} [{u}]" for n, u in COMPONENTS]
    lw = max(len(x) for x in [*labels, "iterations", "sim time [s]", "converged"])
    gap = "   "
    cols: list[list[str]] = []
    for name, case in cases:
        if case is None:
            cells = ["n/a"] * 6
        else:
            parts = [_pm(case["mean"][i], case["std"][i], i, pm) for i in range(6)]
            mw = max(len(m) for m, _ in parts)
            sw = max(len(sd) for _, sd in parts)
            cells = [f"{m:>{mw}} {sd:<{sw}}" for m, sd in parts]
        w = max(len(c) for c in cells)
        col = [f"{name:^{w + 4}}"]
        for i, c in enumerate(cells):
            left, right = (br[0], br[3]) if i == 0 else (br[2], br[5]) if i == 5 else (br[1], br[4])
            col.append(f"{left} {c:>{w}} {right}")
        width = max(len(x) for x in col)
        cols.append([f"{x:<{width}}" for x in col])
    who = ", ".join(
        x for x in (st["scenario"], st["strategy"] and f"strategy {st['strategy']}") if x
    )
    n_gt = st["n_ground_truth"]
    lines = [
        f"eq. (16) over {st['n']} run{'s' if st['n'] != 1 else ''}"
        + (f" ({who})" if who else "")
        + f": mean {pm} std"
        + ("" if n_gt == st["n"] else f" ({n_gt} with ground truth)")
    ]
    for i, label in enumerate(["", *labels]):
        lines.append(f"{label:<{lw}}{gap}{gap.join(col[i] for col in cols)}".rstrip())
    for key, name in (("iterations", "iterations"), ("sim_time_s", "sim time [s]")):
        v = st[key]
        if v is not None:
            lines.append(f"{name:<{lw}}{gap}{v['mean']:.2f} {pm} {v['std']:.2f}")
    lines.append(f"{'converged':<{lw}}{gap}{st['converged']} of {st['n']}")
    after = st["error_after"]
    if after is not None:
        paper = " (paper: 0.395 mm, 0.0181 deg)" if st["scenario"] in (None, "homing") else ""
        lines.append(
            f"after: |mean position| {after['norm_of_mean_position_mm']:.3f} mm, largest mean "
            f"angle {after['max_abs_mean_angle_deg']:.4f} deg{paper}"
        )
    return "\n".join(lines)


def eq16_rich_table(summaries: Sequence[Mapping[str, Any]], *, with_paper: bool = True) -> Any:
    """The same numbers as a ``rich.table.Table`` (iterations, time and count in the caption)."""
    from rich.table import Table

    st = eq16_stats(summaries)
    title = f"eq. (16) over {st['n']} run{'s' if st['n'] != 1 else ''}"
    if st["scenario"]:
        title += f" ({st['scenario']}, strategy {st['strategy']})"
    table = Table(title=title + ": mean ± std")
    table.add_column("", no_wrap=True, min_width=1)
    table.add_column("unit", no_wrap=True, min_width=3)
    cases: list[tuple[str, dict[str, Any] | None]] = [
        ("eps_b (before)", st["error_before"]),
        ("eps_a (after)", st["error_after"]),
    ]
    if with_paper:
        cases += [
            ("paper eps_b", PAPER_EQ16["error_before"]),
            ("paper eps_a", PAPER_EQ16["error_after"]),
        ]
    for name, _ in cases:
        table.add_column(name, justify="right", no_wrap=True, overflow="fold")
    for i, (comp, unit) in enumerate(COMPONENTS):
        cells = []
        for k, (_, case) in enumerate(cases):
            if case is None:
                cells.append("n/a")
            else:
                m, s = _pm(case["mean"][i], case["std"][i], i, "±")
                # one run has no spread: show the value alone (the paper's columns keep theirs)
                cells.append(m if (st["n"] == 1 and k < 2) else f"{m} {s}")
        table.add_row(comp, unit, *cells)
    cap = []
    for key, name in (("iterations", "iterations"), ("sim_time_s", "sim time")):
        v = st[key]
        if v is not None:
            cap.append(
                f"{name} {v['mean']:.2f} ± {v['std']:.2f}" + (" s" if key != "iterations" else "")
            )
    cap.append(f"converged {st['converged']} of {st['n']}")
    table.caption = "; ".join(cap)
    return table


__all__ = [
    "COMPONENTS",
    "PAPER_EQ16",
    "RunData",
    "build_summary",
    "describe_step",
    "eq16_rich_table",
    "eq16_stats",
    "format_eq16",
    "iteration_rows",
    "load_run",
    "render_convergence_png",
    "render_html",
    "write_report",
]
