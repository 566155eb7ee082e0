"""The convergence plot of a run, the paper's Fig. 8: the measured position error and Euler angles
against the target over time, the measurement windows, motion phases and threshold bands."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

from cableref.procedure.log import Event
from cableref.reports.run import RunData, iteration_rows, motion_phases

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c")  # x / a, y / b, z / c
# The incidents marked by a vertical line: where the loop stopped correcting.
_INCIDENT_LINES = (Event.DIVERGED, Event.RETURNED, Event.RETURN_REFUSED)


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
    phases = [(a - t0, b - t0) for a, b in motion_phases(run)]

    panels = (
        (ax_p, "dc_o_mm", run.threshold_mm, "mm", "position error $\\{\\Delta c\\}_O$ [mm]", "xyz"),
        (ax_o, "euler_et_deg", run.threshold_deg, "deg", "Euler angles of $E^T$ [deg]", "abc"),
    )
    t_max = 0.0
    for r in rows:
        t_max = max(t_max, r["t_s"])
    for _, b in phases:
        t_max = max(t_max, b)
    if run.end is not None and run.end.t is not None:
        t_max = max(t_max, run.end.t - t0)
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
            if inc.t is not None and inc.event in _INCIDENT_LINES:
                ax.axvline(inc.t - t0, color="#d62728", lw=1.2, ls=":")
                ax.text(
                    inc.t - t0, 0.02, f" {inc.event.value}", color="#d62728",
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
        parts.append(f"demo {run.demo.scenario}, seed {run.demo.seed}")
    if run.start is not None:
        parts.append(f"target {run.start.target}")
        parts.append(f"strategy {run.start.strategy}")
    head = "Convergence (paper Fig. 8): " + ", ".join(parts)
    if run.end is not None:
        return f"{head}\n{run.end.status.label}: {run.end.message}"
    return f"{head}\n(the log has no end event: run incomplete)"


__all__ = ["render_convergence_png"]
