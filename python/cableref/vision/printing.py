"""A printed pattern at true scale: SVG in millimetres and PDF (``cableref pattern print``).

The sheet carries the pattern (each black square of a board, each black cell of a tag or a
ChArUco marker, one ``rect``), its quiet zone (the white margin the detector needs, outlined by a
thin grey dashed line: keep it white, do not cut inside it), the spec text and a 100 mm scale bar
(ten 10 mm segments, so that a ruler checks the printer's scale: "actual size", no "fit to
page"). The SVG's ``width``/``height`` are in mm with a ``viewBox`` of the same numbers, so one
user unit is one millimetre.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import VisionError
from cableref.base.files import atomic_write_bytes, atomic_write_text
from cableref.vision import apriltag
from cableref.vision.pattern import Pattern

#: Sheets by name, portrait (mm).
SHEETS: dict[str, tuple[float, float]] = {
    "A5": (148.0, 210.0),
    "A4": (210.0, 297.0),
    "A3": (297.0, 420.0),
    "A2": (420.0, 594.0),
    "A1": (594.0, 841.0),
    "A0": (841.0, 1189.0),
    "letter": (215.9, 279.4),
    "legal": (215.9, 355.6),
    "tabloid": (279.4, 431.8),
}
#: The printer's unprintable border (mm), on every side.
PRINTER_MARGIN_MM = 5.0
#: Below the quiet zone: the spec line and the scale bar (mm).
FOOTER_MM = 12.0
SCALE_BAR_MM = 100.0
BAR_LABEL = "100 mm: print at 100 %, keep the dashed quiet zone white"
#: The footer's width (mm): the scale bar and its label.
FOOTER_WIDTH_MM = 190.0


@dataclass(frozen=True)
class Sheet:
    """A sheet's size in mm (as it is printed: landscape when wider than tall)."""

    name: str
    width_mm: float
    height_mm: float


def parse_sheet(text: str) -> tuple[str, float, float]:
    """``A4``, ``letter`` ... or ``WxH`` in mm (``300x200``): name, portrait width and height."""
    t = text.strip()
    for name, (w, h) in SHEETS.items():
        if t.lower() == name.lower():
            return name, w, h
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*[xX]\s*(\d+(?:\.\d+)?)(?:\s*mm)?", t)
    if m:
        w, h = float(m.group(1)), float(m.group(2))
        if not (20.0 <= w <= 5000.0 and 20.0 <= h <= 5000.0):
            raise VisionError(f"--sheet: {text!r}: each side must be 20 to 5000 mm")
        return f"{w:g}x{h:g} mm", min(w, h), max(w, h)
    raise VisionError(f"--sheet: {text!r} is not one of {', '.join(SHEETS)} or WxH in mm")


def black_rects(pattern: Pattern) -> NDArray[np.float64]:
    """Every black area of the pattern as ``[x0, y0, x1, y1]`` in the board frame (m): a
    chessboard's squares, an AprilTag grid's cells, a ChArUco board's squares and marker cells."""
    if pattern.kind == "scene":
        raise VisionError(f"pattern {pattern}: a scene is no printed pattern")
    if pattern.kind == "apriltag-grid":
        return apriltag.black_cells(pattern)
    s = pattern.square
    nx, ny = pattern.squares
    q, p = np.mgrid[0:ny, 0:nx]
    if pattern.kind == "chessboard":
        black = (p + q) % 2 == 0  # the square spanning [-s, 0] x [-s, 0] is black
    else:
        black = _charuco_black_squares(pattern)
    x0 = (p[black] - 1) * s
    y0 = (q[black] - 1) * s
    rects = [np.column_stack([x0, y0, x0 + s, y0 + s]).astype(np.float64)]
    if pattern.kind == "charuco":
        rects.append(_charuco_marker_cells(pattern))
    return np.vstack(rects)


def _charuco_black_squares(pattern: Pattern) -> NDArray[np.bool_]:
    """Which squares OpenCV's ChArUco board has black (sampled next to their top-left corner,
    in the white margin around a marker)."""
    nx, ny = pattern.squares
    k = 40
    img = pattern.charuco_board.generateImage((nx * k, ny * k), marginSize=0)
    probe = img[2::k, 2::k][:ny, :nx]
    return np.asarray(probe < 128)


def _charuco_marker_cells(pattern: Pattern) -> NDArray[np.float64]:
    board = pattern.charuco_board
    d = board.getDictionary()
    n = int(d.markerSize) + 2
    out = []
    for corners, mid in zip(board.getObjPoints(), board.getIds().reshape(-1), strict=True):
        c = np.asarray(corners, dtype=np.float64).reshape(4, 3)
        ox, oy = c[0, 0] - pattern.square, c[0, 1] - pattern.square  # cableref's frame
        cell = (c[1, 0] - c[0, 0]) / n
        bits = np.asarray(cv2.aruco.generateImageMarker(d, int(mid), n)) < 128
        rr, cc = np.nonzero(bits)
        x0, y0 = ox + cc * cell, oy + rr * cell
        out.append(np.column_stack([x0, y0, x0 + cell, y0 + cell]))
    return np.vstack(out)


@dataclass(frozen=True)
class Layout:
    """Where everything goes on the sheet (mm, origin at the sheet's top-left, y down)."""

    sheet: Sheet
    rects: NDArray[np.float64]  # (N, 4) black rectangles on the sheet
    quiet: tuple[float, float, float, float]  # the quiet zone's outer rectangle
    text_xy: tuple[float, float]
    bar_xy: tuple[float, float]
    text: str


def layout(pattern: Pattern, sheet: str = "A4") -> Layout:
    """The pattern on the sheet at true scale, centred, landscape when that fits and portrait
    does not; a VisionError naming the size needed when neither does."""
    name, sw, sh = parse_sheet(sheet)
    rects_m = black_rects(pattern)
    ex0, ey0, ex1, ey1 = pattern.extent
    qz = pattern.quiet_zone
    w = (ex1 - ex0 + 2 * qz) * 1000.0
    h = (ey1 - ey0 + 2 * qz) * 1000.0 + FOOTER_MM
    need_w = max(w, FOOTER_WIDTH_MM) + 2 * PRINTER_MARGIN_MM
    need_h = h + 2 * PRINTER_MARGIN_MM
    # landscape first for a wide pattern, portrait first for a tall one
    orders = ((sh, sw), (sw, sh)) if need_w >= need_h else ((sw, sh), (sh, sw))
    for width, height in orders:
        if need_w <= width and need_h <= height:
            break
    else:
        raise VisionError(
            f"pattern {pattern}: needs {need_w:.0f} x {need_h:.0f} mm with its quiet zone, scale "
            f"bar and the printer's {PRINTER_MARGIN_MM:g} mm border; {name} is {sw:g} x {sh:g} mm "
            "(use a larger --sheet or smaller squares)"
        )
    # the quiet zone's top-left corner on the sheet, the block centred
    qx = 0.5 * (width - w)
    qy = 0.5 * (height - h)
    ox = qx + qz * 1000.0 - ex0 * 1000.0  # the board frame's origin on the sheet
    oy = qy + qz * 1000.0 - ey0 * 1000.0
    rects = rects_m * 1000.0 + np.array([ox, oy, ox, oy])
    text = f"cableref {pattern.canonical_spec}"
    if pattern.kind == "chessboard":
        text += (
            f"   {pattern.cols}x{pattern.rows} inner corners, squares {pattern.square * 1e3:g} mm"
        )
    elif pattern.kind == "apriltag-grid":
        text += f"   tags {pattern.square * 1e3:g} mm, gap {(pattern.gap or 0) * 1e3:g} mm"
    else:
        text += (
            f"   squares {pattern.square * 1e3:g} mm, markers {(pattern.marker or 0) * 1e3:g} mm"
        )
    foot = qy + h - FOOTER_MM
    fx = min(qx, 0.5 * (width - FOOTER_WIDTH_MM))  # the footer within the sheet
    return Layout(
        sheet=Sheet(name, width, height),
        rects=rects,
        quiet=(qx, qy, qx + w, qy + h - FOOTER_MM),
        text_xy=(fx, foot + 4.0),
        bar_xy=(fx, foot + 7.0),
        text=text,
    )


def _n(v: float) -> str:
    s = f"{v:.4f}".rstrip("0").rstrip(".")
    return s if s not in ("-0", "") else "0"


def svg(pattern: Pattern, sheet: str = "A4") -> str:
    """The sheet as SVG text (mm: ``width="297mm"`` and ``viewBox="0 0 297 210"``)."""
    lay = layout(pattern, sheet)
    w, h = lay.sheet.width_mm, lay.sheet.height_mm
    cls = "square" if pattern.kind == "chessboard" else "cell"
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{_n(w)}mm" height="{_n(h)}mm" '
        f'viewBox="0 0 {_n(w)} {_n(h)}" shape-rendering="crispEdges">',
        f"<title>{_escape(lay.text)}</title>",
        f'<rect class="sheet" x="0" y="0" width="{_n(w)}" height="{_n(h)}" fill="#fff"/>',
    ]
    qx0, qy0, qx1, qy1 = lay.quiet
    out.append(
        f'<rect class="quiet-zone" x="{_n(qx0)}" y="{_n(qy0)}" width="{_n(qx1 - qx0)}" '
        f'height="{_n(qy1 - qy0)}" fill="none" stroke="#999" stroke-width="0.2" '
        'stroke-dasharray="2 2"/>'
    )
    out.append(f'<g class="pattern" fill="#000" data-spec="{_escape(pattern.canonical_spec)}">')
    for x0, y0, x1, y1 in lay.rects:
        out.append(
            f'<rect class="{cls}" x="{_n(x0)}" y="{_n(y0)}" width="{_n(x1 - x0)}" '
            f'height="{_n(y1 - y0)}"/>'
        )
    out.append("</g>")
    tx, ty = lay.text_xy
    out.append(
        f'<text x="{_n(tx)}" y="{_n(ty)}" font-family="sans-serif" font-size="3">'
        f"{_escape(lay.text)}</text>"
    )
    bx, by = lay.bar_xy
    out.append('<g class="scale-bar">')
    out.append(
        f'<rect class="scale" x="{_n(bx)}" y="{_n(by)}" width="{_n(SCALE_BAR_MM)}" height="3" '
        'fill="none" stroke="#000" stroke-width="0.2"/>'
    )
    for i in range(0, 10, 2):
        out.append(
            f'<rect class="scale-segment" x="{_n(bx + 10.0 * i)}" y="{_n(by)}" width="10" '
            'height="3" fill="#000"/>'
        )
    out.append(
        f'<text x="{_n(bx + SCALE_BAR_MM + 3)}" y="{_n(by + 2.6)}" font-family="sans-serif" '
        f'font-size="3">{BAR_LABEL}</text>'
    )
    out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _escape(text: str) -> str:
    return (
        text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
    )


def pdf(pattern: Pattern, sheet: str = "A4") -> bytes:
    """The same sheet as a one-page PDF (matplotlib), at true scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    lay = layout(pattern, sheet)
    w, h = lay.sheet.width_mm, lay.sheet.height_mm
    fig = plt.figure(figsize=(w / 25.4, h / 25.4))
    try:
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.axis("off")
        for x0, y0, x1, y1 in lay.rects:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc="black", lw=0, aa=False))
        qx0, qy0, qx1, qy1 = lay.quiet
        ax.add_patch(
            Rectangle((qx0, qy0), qx1 - qx0, qy1 - qy0, fill=False, ec="#999", lw=0.5, ls="--")
        )
        bx, by = lay.bar_xy
        ax.add_patch(Rectangle((bx, by), SCALE_BAR_MM, 3, fill=False, ec="black", lw=0.5))
        for i in range(0, 10, 2):
            ax.add_patch(Rectangle((bx + 10.0 * i, by), 10, 3, fc="black", lw=0))
        ax.text(bx + SCALE_BAR_MM + 3, by + 2.6, BAR_LABEL, fontsize=8.5)
        ax.text(*lay.text_xy, lay.text, fontsize=8.5)
        buf = io.BytesIO()
        fig.savefig(buf, format="pdf")
    finally:
        plt.close(fig)
    return buf.getvalue()


def write(pattern: Pattern, path: str | Path, sheet: str = "A4") -> Layout:
    """Write the sheet to ``path`` (``.svg`` or ``.pdf``, atomically); its layout."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".svg":
        atomic_write_text(p, svg(pattern, sheet))
    elif suffix == ".pdf":
        atomic_write_bytes(p, pdf(pattern, sheet))
    else:
        raise VisionError(f"-o {p}: write .svg or .pdf, not {suffix or 'no extension'!r}")
    umask = os.umask(0)
    os.umask(umask)
    with contextlib.suppress(OSError):  # a file to share and print, not the temporary's 0600
        os.chmod(p, 0o666 & ~umask)
    return layout(pattern, sheet)


__all__ = ["SHEETS", "Layout", "black_rects", "layout", "parse_sheet", "pdf", "svg", "write"]
