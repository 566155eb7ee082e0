"""The report page of a run: a self-contained ``report.html`` (the plot embedded as base64) with
the outcome, eq. (16) against the ground truth for a demo, the parameters and the iterations."""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cableref.reports.eq16 import COMPONENTS, PAPER_EQ16, flat_error, pm_parts
from cableref.reports.run import LOG_NAME, TIME_PHASES, RunData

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
.bar { display: flex; width: 24em; height: 1em; background: #f3f3f3; }
.bar span { display: block; height: 100%; }
.ph-wait_s { background: #9ecae1; } .ph-window_s { background: #3182bd; }
.ph-compute_s { background: #e6550d; } .ph-move_s { background: #fdae6b; }
.ph-settle_s { background: #a1d99b; }
.key { display: inline-block; width: 0.9em; height: 0.9em; vertical-align: middle; }
"""

#: The phases of an iteration as the report names them (TIME_PHASES order).
_PHASE_NAMES = {
    "wait_s": "waiting for fresh frames",
    "window_s": "measurement window",
    "compute_s": "computation",
    "move_s": "move",
    "settle_s": "settle",
}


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


def _eq16_html(run: RunData) -> str:
    gt = run.ground_truth
    if gt is None:
        return (
            "<h2>Error against the ground truth (eq. 16)</h2><p class='note'>Not a demo run: "
            "no ground truth in the log.</p>"
        )
    before = flat_error(gt.get("error_before"))
    after = flat_error(gt.get("error_after"))
    thr = (run.threshold_mm, run.threshold_deg)
    # The paper's eq. (16) is for homing; next to another scenario it would mislead.
    paper = run.demo is None or run.demo.scenario == "homing"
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
                m, sd = pm_parts(PAPER_EQ16[case]["mean"][i], PAPER_EQ16[case]["std"][i], i, "±")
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


def _time_table_html(rows: Sequence[Mapping[str, Any]], totals: Mapping[str, Any]) -> str:
    """Per iteration, the seconds of each phase and a bar of their shares (the longest
    iteration fills the bar); then the run's totals."""
    if not rows:
        return ""

    def secs(t: Mapping[str, Any]) -> list[float | None]:
        return [t.get(k) if isinstance(t.get(k), int | float) else None for k in TIME_PHASES]

    longest = max((sum(v or 0.0 for v in secs(r.get("time_s") or {})) for r in rows), default=0)
    head = (
        "<tr><th>iteration</th>"
        + "".join(
            f"<th><span class='key ph-{k}'></span> {_e(_PHASE_NAMES[k])} [s]</th>"
            for k in TIME_PHASES
        )
        + "<th>share</th></tr>"
    )
    body = []
    for r in rows:
        vals = secs(r.get("time_s") or {})
        bar = "".join(
            f"<span class='ph-{k}' style='width:{100 * v / longest:.2f}%' "
            f"title='{_e(_PHASE_NAMES[k])}: {v:.3f} s'></span>"
            for k, v in zip(TIME_PHASES, vals, strict=True)
            if v and longest > 0
        )
        body.append(
            f"<tr><td class='num'>{_e(r.get('iteration'))}</td>"
            + "".join(_num(v, "{:.3f}") for v in vals)
            + f"<td><div class='bar'>{bar}</div></td></tr>"
        )
    tot = [totals.get(k) for k in TIME_PHASES]
    body.append("<tr><th>total</th>" + "".join(_num(v, "{:.3f}") for v in tot) + "<td></td></tr>")
    elapsed, other = totals.get("elapsed_s"), totals.get("other_s")
    note = ""
    if isinstance(elapsed, int | float) and isinstance(other, int | float):
        note = (
            f"<p class='note'>Procedure time {elapsed:.2f} s, of which {other:.2f} s in no "
            "phase above (the start, the end record, an R<sub>og</sub> probe).</p>"
        )
    return (
        "<h2>Where the time went</h2><p class='note'>Each iteration: waiting for frames taken "
        "after the move (settle by capture stamps or by stillness), the measurement window, "
        "the computation up to the next command (pose error, strategy, planning and checking "
        "the move), the move until the controller is idle, and a fixed settle.</p>"
        f"<table>{head}{''.join(body)}</table>{note}"
    )


def render_html(run: RunData, png: bytes, summary: Mapping[str, Any]) -> str:
    """The self-contained report page (the PNG embedded as base64)."""
    status = str(summary.get("status", "incomplete"))
    good = bool(summary.get("converged"))
    b64 = base64.b64encode(png).decode("ascii")
    rows = summary.get("per_iteration", [])
    info: list[tuple[str, Any]] = [("run directory", str(run.run_dir))]
    if run.demo is not None:
        info += [
            ("demo scenario", run.demo.scenario),
            ("seed", run.demo.seed),
            ("cell", run.demo.cell),
            ("clock", "virtual (simulated seconds)" if run.simulated else "wall clock"),
        ]
    if run.start is not None:
        info += [("target", run.start.target), ("strategy", run.start.strategy)]
    if run.end is not None:
        info += [
            ("status", run.end.status.label),
            ("corrections (moves)", run.end.iterations),
            ("procedure time [s]", run.end.elapsed_s),
            ("message", run.end.message),
        ]
    if run.summary is not None:
        info.append(("simulated time of the referencing [s]", run.summary.sim_time_s))
    if run.unreadable:
        info.append(("log lines that are no record (skipped)", len(run.unreadable)))

    params: list[tuple[str, Any]] = list(run.params.items())
    if run.summary is not None:
        params.append(
            ("R_og error of the cell config [deg] (sim)", list(run.summary.rog_error_deg))
        )
    if run.perturbed is not None:
        params.append(("perturbation [mm]", list(run.perturbed.drift_mm)))
        params.append(("perturbation [deg]", list(run.perturbed.drift_deg)))
    if run.start is not None:
        params.append(("commanded pose at start [m, rad]", list(run.start.commanded)))
    if run.end is not None:
        params.append(("commanded pose at end [m, rad]", list(run.end.final_commanded)))

    incidents = ""
    if run.incidents:
        items = []
        for i in run.incidents:
            rest = {k: v for k, v in i.to_json().items() if k not in ("event", "t")}
            t = math.nan if i.t is None else i.t
            items.append(
                f"<li>t = {t - run.t0:.2f} s: <b>{_e(i.event.value)}</b> "
                f"{_e(rest.get('message') or _fmt_value(rest))}</li>"
            )
        incidents = f"<h2>Other events</h2><ul>{''.join(items)}</ul>"

    title = "cableref run report"
    if run.demo is not None:
        title += f": demo {run.demo.scenario} (seed {run.demo.seed})"
    elif run.start is not None:
        title += f": target {run.start.target}"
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
{_time_table_html(rows, summary.get("time_s") or {})}
{incidents}
<p class="note">Generated by <code>cableref report</code> from {_e(LOG_NAME)} at
{_e(summary.get("generated_at", ""))}.</p>
</body></html>
"""


__all__ = ["render_html"]
