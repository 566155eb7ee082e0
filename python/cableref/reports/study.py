"""The map of a study (``cableref study report DIR``): heat maps over two axes, one panel per
strategy (and per value of every other axis), of the converged share, the mean iterations and the
95th percentile of the final error, as one HTML page (the images embedded) and a CSV of the
aggregates. Rows of both sensors (two studies of the same cases) are compared cell by cell: the
converged share within 2 points and the final error's median within 20 % agree.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cableref.base.errors import InputError
from cableref.base.files import atomic_write_bytes, atomic_write_text

#: The outcome columns of a study's rows (a spec's ``outcomes`` names some of them).
OUTCOME_COLUMNS = (
    "converged",
    "iterations",
    "moves",
    "error_before_mm",
    "error_before_deg",
    "final_error_mm",
    "final_error_deg",
    "final_position_mm",
    "final_orientation_deg",
    "measured_error_mm",
    "measured_error_deg",
    "sim_time_s",
    "rog_estimate_error_deg",
    "message",
    "version",
    "wall_s",
    "worker",
)
#: Columns of a study's rows that are not axes: the case, its outcome, its error.
NOT_AXES = {
    "case_id",
    "case",
    "replicate",
    "seed",
    "sensor",
    "cell",
    "status",
    "error",
    *OUTCOME_COLUMNS,
}
METRICS = (
    ("converged_share", "converged share", "%.0f%%", 100.0),
    ("mean_iterations", "mean iterations", "%.1f", 1.0),
    ("p95_final_error_mm", "p95 final error (mm)", "%.3f", 1.0),
)
AGREE_SHARE_POINTS = 2.0
AGREE_MEDIAN_RATIO = 0.20


def label(v: Any) -> str:
    """An axis value as the page and the CSV show it (a list as ``30,0,0``)."""
    if isinstance(v, list | tuple):
        return ",".join(f"{x:g}" for x in v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def axes_of(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The axes of a study's rows: the columns that are not outcomes and take several values."""
    if not rows:
        return []
    names = [k for k in rows[0] if k not in NOT_AXES]
    return [k for k in names if len({label(r[k]) for r in rows}) > 1]


def _stats(group: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in group if r.get("status") not in ("error", "timeout", "crashed")]
    conv = [bool(r["converged"]) for r in ok if r.get("converged") is not None]
    its = [r["iterations"] for r in ok if r.get("iterations") is not None]
    err = [r["final_error_mm"] for r in ok if r.get("final_error_mm") is not None]
    return {
        "n": len(group),
        "failed": len(group) - len(ok),
        "converged_share": float(np.mean(conv)) if conv else math.nan,
        "mean_iterations": float(np.mean(its)) if its else math.nan,
        "median_final_error_mm": float(np.median(err)) if err else math.nan,
        "p95_final_error_mm": float(np.percentile(err, 95)) if err else math.nan,
    }


def _order(rows: Sequence[dict[str, Any]], name: str) -> list[str]:
    """An axis's values in their order of first appearance by case (the spec's order)."""
    seen: dict[str, None] = {}
    for r in sorted(rows, key=lambda r: r.get("case", 0)):
        seen.setdefault(label(r[name]), None)
    return list(seen)


def aggregates(
    rows: Sequence[dict[str, Any]], x: str, y: str, panel: str | None
) -> tuple[list[dict[str, Any]], list[str]]:
    """One aggregate per sensor, panel value, other axes' values, x and y; and the facet keys
    (the other axes) in order."""
    axes = axes_of(rows)
    facets = [a for a in axes if a not in (x, y, panel)]
    keys = ["sensor", *([panel] if panel else []), *facets, y, x]
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(label(r.get(k)) for k in keys), []).append(r)
    order = {k: _order(rows, k) for k in keys}
    out = []
    for key in sorted(
        groups, key=lambda t: [order[k].index(v) for k, v in zip(keys, t, strict=True)]
    ):
        out.append({**dict(zip(keys, key, strict=True)), **_stats(groups[key])})
    return out, facets


def _figure(
    aggs: list[dict[str, Any]],
    rows: Sequence[dict[str, Any]],
    x: str,
    y: str,
    panel: str | None,
    facets: list[str],
    metric: tuple[str, str, str, float],
) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, title, fmt, scale = metric
    xs, ys = _order(rows, x), _order(rows, y)
    cols = _order(rows, panel) if panel else [""]
    facet_rows = sorted(
        {tuple(a[k] for k in ["sensor", *facets]) for a in aggs},
        key=lambda t: [
            (
                _order(rows, k) if k != "sensor" else sorted({label(r["sensor"]) for r in rows})
            ).index(v)
            for k, v in zip(["sensor", *facets], t, strict=True)
        ],
    )
    fig, axs = plt.subplots(
        len(facet_rows),
        len(cols),
        squeeze=False,
        figsize=(
            0.8 + max(2.6, 0.75 * len(xs)) * len(cols),
            0.6 + max(1.9, 0.45 * len(ys) + 1.3) * len(facet_rows),
        ),
    )
    finite = [a[key] for a in aggs if not math.isnan(a[key])]
    vmax = (1.0 if key == "converged_share" else max(finite, default=1.0)) or 1.0
    for (i, fr), (j, col) in itertools.product(enumerate(facet_rows), enumerate(cols)):
        ax = axs[i][j]
        grid = np.full((len(ys), len(xs)), np.nan)
        for a in aggs:
            if tuple(a[k] for k in ["sensor", *facets]) == fr and (not panel or a[panel] == col):
                grid[ys.index(a[y]), xs.index(a[x])] = a[key]
        cmap = "RdYlGn" if key == "converged_share" else "viridis_r"
        ax.imshow(grid, cmap=cmap, vmin=0.0, vmax=vmax, aspect="auto")
        for (r, c), v in np.ndenumerate(grid):
            if not math.isnan(v):
                f = v / vmax  # RdYlGn is dark at both ends, viridis_r at its top only
                dark = (f < 0.15 or f > 0.85) if key == "converged_share" else f > 0.6
                color = "white" if dark else "black"
                ax.text(c, r, fmt % (v * scale), ha="center", va="center", fontsize=7, color=color)
        ax.set_xticks(range(len(xs)), xs, fontsize=7, rotation=30)
        ax.set_yticks(range(len(ys)), ys, fontsize=7)
        ax.set_xlabel(x, fontsize=8)
        ax.set_ylabel(y, fontsize=8)
        head = f"{panel} {col}" if panel else ""
        rest = ", ".join(f"{k} {v}" for k, v in zip(["sensor", *facets], fr, strict=True))
        ax.set_title(f"{head}\n{rest}" if head else rest, fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


def compare_sensors(
    aggs: list[dict[str, Any]], panel: str | None, facets: list[str], x: str, y: str
) -> list[dict[str, Any]]:
    """Where the rendered and the surrogate sensor's aggregates of one cell agree."""
    keys = [*([panel] if panel else []), *facets, y, x]
    by: dict[tuple[str, ...], dict[str, dict[str, Any]]] = {}
    for a in aggs:
        by.setdefault(tuple(a[k] for k in keys), {})[a["sensor"]] = a
    out = []
    for key, s in by.items():
        if "rendered" not in s or "surrogate" not in s:
            continue
        r, g = s["rendered"], s["surrogate"]
        d_share = 100.0 * (g["converged_share"] - r["converged_share"])
        ratio = (
            g["median_final_error_mm"] / r["median_final_error_mm"] - 1.0
            if r["median_final_error_mm"]
            else math.nan
        )
        out.append(
            {
                **dict(zip(keys, key, strict=True)),
                "share_diff_points": d_share,
                "median_ratio": ratio,
                "agree": bool(
                    abs(d_share) <= AGREE_SHARE_POINTS and abs(ratio) <= AGREE_MEDIAN_RATIO
                ),
            }
        )
    return out


def _table(items: list[dict[str, Any]]) -> str:
    if not items:
        return "<p>none</p>"
    cols = list(items[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_cell(it[c]))}</td>" for c in cols) + "</tr>"
        for it in items
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _cell(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else label(v)


def write_study_report(
    rows: Sequence[dict[str, Any]],
    out_dir: Path,
    *,
    x: str | None = None,
    y: str | None = None,
    panel: str | None = "strategy",
    title: str = "study",
) -> dict[str, Path]:
    """``study.html`` and ``aggregates.csv`` in ``out_dir`` (atomically): the heat maps over
    ``x`` and ``y`` (default: the first two axes besides ``panel``), a panel per ``panel`` value."""
    if not rows:
        raise InputError("study report: no rows")
    axes = axes_of(rows)
    if panel is not None and panel not in axes:
        panel = None
    free = [a for a in axes if a != panel]
    x = x or (free[0] if free else None)
    y = y or (free[1] if len(free) > 1 else None)
    if x is not None and y is None:  # one axis: maps of one row
        rows = [{**r, "all": "all"} for r in rows]
        y = "all"
    for name, v in (("--x", x), ("--y", y)):
        if v is None:
            raise InputError(
                f"study report: {name}: the study has too few axes ({', '.join(axes) or 'none'})"
            )
        if v not in rows[0]:
            raise InputError(f"study report: {name} {v}: not a column ({', '.join(axes)})")
    assert x is not None and y is not None
    if x == y:
        raise InputError(f"study report: --x and --y are both {x}")
    aggs, facets = aggregates(rows, x, y, panel)
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(aggs[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(aggs)
    csv_path = out_dir / "aggregates.csv"
    atomic_write_text(csv_path, buf.getvalue())
    imgs = []
    for m in METRICS:
        png = base64.b64encode(_figure(aggs, rows, x, y, panel, facets, m)).decode()
        imgs.append(
            f'<figure><img alt="{html.escape(m[1])}" class="map" data-metric="{m[0]}" '
            f'src="data:image/png;base64,{png}"></figure>'
        )
    sensors: dict[str, int] = {}
    for r in rows:
        sensors[label(r["sensor"])] = sensors.get(label(r["sensor"]), 0) + 1
    failed = [
        {"case": r["case"], "seed": r["seed"], "status": r["status"], "error": r.get("error") or ""}
        for r in rows
        if r.get("status") in ("error", "timeout", "crashed")
    ][:50]
    cmp_rows = compare_sensors(aggs, panel, facets, x, y)
    used = ", ".join(f"{k}: {v}" for k, v in sensors.items())
    counts = (
        f"{len(rows)} rows; sensor per row: {used}; axes: {', '.join(axes)}; "
        f"x = {x}, y = {y}, panels by {panel or '-'}"
    )
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;margin:1.5em}} table{{border-collapse:collapse;font-size:12px}}
td,th{{border:1px solid #bbb;padding:2px 6px}} img.map{{max-width:100%}}</style></head><body>
<h1>{html.escape(title)}</h1>
<p id="counts">{html.escape(counts)}</p>
{"".join(imgs)}
<h2>Sensors compared</h2><p>agree: converged share within {AGREE_SHARE_POINTS:g} points
and the final error's median within {AGREE_MEDIAN_RATIO:.0%}</p>
<div id="compare">{_table(cmp_rows)}</div>
<h2>Aggregates</h2><div id="aggregates">{_table(aggs)}</div>
<h2>Failed cases</h2><div id="failed">{_table(failed)}</div>
</body></html>
"""
    html_path = out_dir / "study.html"
    atomic_write_bytes(html_path, page.encode())
    return {"report_html": html_path, "aggregates_csv": csv_path}


__all__ = ["aggregates", "axes_of", "compare_sensors", "label", "write_study_report"]
