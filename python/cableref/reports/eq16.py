"""Eq. (16) of the paper: the mean +- std of the error before and after referencing against the
ground truth, over several demo runs (their ``summary`` events), as text or as a rich table.

Units: mm and degrees, as the paper's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cableref.base.errors import InputError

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


def flat_error(entry: Mapping[str, Any] | None) -> list[float] | None:
    """An error entry ``{position_mm [3], orientation_deg [3]}`` as a 6-vector."""
    if not entry:
        return None
    try:
        v = [float(x) for x in entry["position_mm"]] + [float(x) for x in entry["orientation_deg"]]
    except (KeyError, TypeError, ValueError):
        return None
    return v if len(v) == 6 else None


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
    pairs = [
        (flat_error(s.get("error_before")), flat_error(s.get("error_after"))) for s in summaries
    ]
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


def pm_parts(mean: float, std: float, i: int, pm: str) -> tuple[str, str]:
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
            parts = [pm_parts(case["mean"][i], case["std"][i], i, pm) for i in range(6)]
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
                m, s = pm_parts(case["mean"][i], case["std"][i], i, "±")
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
    "eq16_rich_table",
    "eq16_stats",
    "flat_error",
    "format_eq16",
    "pm_parts",
]
