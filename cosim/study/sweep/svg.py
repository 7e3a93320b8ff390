"""Line charts as SVG text: the sweep's figures without matplotlib.

One job: draw panels of lines (a median with its min-max band per value of a hue parameter)
against a numeric axis, linear or logarithmic, sharing one y axis, as a standalone SVG
document that a browser shows inline in ``report.html``.  matplotlib's import and rasterizing
cost about 1.4 s of CPU for the three figures of ``sweep_small``, more than its eight runs
together; this writes the same content in milliseconds (issue 22: a sweep of short runs is
bound by its runs).  The data coordinates of every drawn point can be read back
(:func:`data_points`), which the tests compare with the table.
"""

from __future__ import annotations

import html
import math
import re
from dataclasses import dataclass, field

#: matplotlib's "tab10" colours, so the sweep figures look like the run report's
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
          "#bcbd22", "#17becf")


#: (marker, dash pattern, marker radius px) of the lines of a panel, in order: open markers of
#: decreasing size and different dashes, so lines that coincide (a parameter without effect) all
#: stay visible
LINE_STYLES = (("o", "", 4.5), ("s", "6,3", 3.5), ("^", "6,2,1.5,2", 2.9), ("D", "1.5,2.5", 2.2),
               ("v", "", 1.9), ("P", "6,3", 1.6), ("X", "6,2,1.5,2", 1.4), ("*", "1.5,2.5", 1.2))


def _marker(shape: str, x: float, y: float, r: float, color: str) -> str:
    """One open marker (matplotlib's shapes o s ^ D v P X *) of radius ``r`` at (x, y)."""
    paint = f'fill="none" stroke="{color}" stroke-width="1.2"'
    if shape == "o":
        return f'<circle cx="{x:.2f}" cy="{y:.2f}" r="{r}" {paint}/>'
    if shape == "s":
        return f'<rect x="{x - r:.2f}" y="{y - r:.2f}" width="{2 * r}" height="{2 * r}" {paint}/>'
    corners = {"^": ((0, -1.2), (1.05, 0.6), (-1.05, 0.6)), "v": ((0, 1.2), (1.05, -0.6), (-1.05, -0.6)),
               "D": ((0, -1.3), (1.0, 0), (0, 1.3), (-1.0, 0))}
    if shape in corners:
        pts = " ".join(f"{x + r * a:.2f},{y + r * b:.2f}" for a, b in corners[shape])
        return f'<polygon points="{pts}" {paint}/>'
    arms = {"P": ((1, 0), (0, 1)), "X": ((0.7, 0.7), (0.7, -0.7)), "*": ((1, 0), (0.5, 0.87), (0.5, -0.87))}
    d = " ".join(f"M{x - r * a:.2f} {y - r * b:.2f}L{x + r * a:.2f} {y + r * b:.2f}" for a, b in arms[shape])
    return f'<path d="{d}" {paint}/>'


@dataclass
class Series:
    """One line: ``y`` (the median) at ``x``, and the band ``lo``..``hi`` when they differ.

    Attributes
    ----------
    label : str or None
        The legend's entry (None: no entry).
    x, y : list of float
        The points, x ascending.
    lo, hi : list of float, optional
        The band's lower and upper edges at each x.
    """

    label: str | None
    x: list[float]
    y: list[float]
    lo: list[float] | None = None
    hi: list[float] | None = None


@dataclass
class Panel:
    """One panel: its x label and scale, its lines, an optional horizontal reference line.

    Attributes
    ----------
    xlabel : str
        Below the x axis.
    series : list of Series
        The lines, drawn in the colours of :data:`COLORS` in this order.
    log_x : bool
        A logarithmic x axis (positive x only).
    hline : (float, str), optional
        A dashed horizontal line at y and its legend label (the limit 1 of condition (19)).
    legend : bool
        Draw the legend box (of the labelled lines and the hline).
    """

    xlabel: str
    series: list[Series]
    log_x: bool = False
    hline: tuple[float, str] | None = None  # (y, legend label)
    legend: bool = True


@dataclass
class _Axis:
    lo: float
    hi: float
    log: bool
    ticks: list[float] = field(default_factory=list)

    def frac(self, v: float) -> float:
        if self.log:
            return (math.log10(v) - math.log10(self.lo)) / (math.log10(self.hi) - math.log10(self.lo))
        return (v - self.lo) / (self.hi - self.lo)


def _fmt(v: float) -> str:
    return f"{v:.4g}".replace("e+0", "e").replace("e-0", "e-")


def _linear_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    span = hi - lo
    raw = span / max(1, n)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    count = int(math.floor((hi - first) / step + 1e-9)) + 1
    return [round(first + i * step, 12) for i in range(count)]


def _axis(values: list[float], log: bool) -> _Axis:
    """Limits padded by 5 % (in log space for a log axis) and ticks inside them."""
    vals = [v for v in values if math.isfinite(v) and (v > 0 or not log)]
    if not vals:
        return _Axis(0.0, 1.0, False, [0.0, 0.5, 1.0])
    lo, hi = min(vals), max(vals)
    if log:
        a, b = math.log10(lo), math.log10(hi)
        if b - a < 1e-12:
            a, b = a - 0.5, b + 0.5
        pad = 0.05 * (b - a)
        ax = _Axis(10 ** (a - pad), 10 ** (b + pad), True)
        decades = [10.0 ** k for k in range(math.floor(a - pad), math.ceil(b + pad) + 1)]
        ticks = [d for d in decades if ax.lo <= d <= ax.hi]
        if len(ticks) < 2:  # less than a decade: 1-2-5 steps within it
            ticks = [m * d for d in decades for m in (1, 2, 5) if ax.lo <= m * d <= ax.hi]
        ax.ticks = ticks
        return ax
    if hi - lo < 1e-12 * max(1.0, abs(hi)):
        lo, hi = lo - 0.5 * max(1.0, abs(lo)), hi + 0.5 * max(1.0, abs(hi))
    pad = 0.05 * (hi - lo)
    ax = _Axis(lo - pad, hi + pad, False)
    ax.ticks = [t for t in _linear_ticks(ax.lo, ax.hi) if ax.lo <= t <= ax.hi]
    return ax


#: panel geometry (px): width, height, plot-area margins
W, H = 380, 290
LEFT, RIGHT, TOP, BOTTOM = 64, 14, 44, 46


def figure(panels: list[Panel], title: str, ylabel: str, log_y: bool = False) -> str:
    """A standalone SVG document: ``panels`` side by side, one shared y axis.

    Parameters
    ----------
    panels : list of Panel
        Left to right.
    title : str
        Above the panels.
    ylabel : str
        The shared y axis' label (left of the first panel).
    log_y : bool
        A logarithmic y axis (positive values only are drawn).
    """
    ys: list[float] = []
    for p in panels:
        for s in p.series:
            ys += s.y + (s.lo or []) + (s.hi or [])
        if p.hline is not None:
            ys.append(p.hline[0])
    yax = _axis(ys, log_y)
    esc = html.escape
    width = W * len(panels)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{H}" '
           f'viewBox="0 0 {width} {H}" font-family="DejaVu Sans, Arial, sans-serif" font-size="11">',
           f"<title>{esc(title)}</title>",
           f'<rect width="{width}" height="{H}" fill="white"/>',
           f'<text x="{width / 2:.1f}" y="18" text-anchor="middle" font-size="13">{esc(title)}</text>']
    for i, p in enumerate(panels):  # each panel its y label: one cut out of the figure still says it
        out += _panel(p, i * W, yax, ylabel)
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _panel(p: Panel, x0: float, yax: _Axis, ylabel: str) -> list[str]:
    esc = html.escape
    xs = [v for s in p.series for v in s.x]
    xax = _axis(xs, p.log_x)
    left, right, top, bottom = x0 + LEFT, x0 + W - RIGHT, TOP, H - BOTTOM

    def px(v: float) -> float:
        return left + xax.frac(v) * (right - left)

    def py(v: float) -> float:
        return bottom - yax.frac(v) * (bottom - top)

    def ok(x: float, y: float) -> bool:
        return (math.isfinite(x) and math.isfinite(y) and (x > 0 or not xax.log) and (y > 0 or not yax.log)
                and xax.lo <= x <= xax.hi and yax.lo <= y <= yax.hi)

    out = [f'<g class="panel" data-xlabel="{esc(p.xlabel)}" data-ylabel="{esc(ylabel)}" '
           f'data-xscale="{"log" if xax.log else "linear"}" data-yscale="{"log" if yax.log else "linear"}">']
    for t in xax.ticks:
        out.append(f'<line x1="{px(t):.2f}" y1="{top}" x2="{px(t):.2f}" y2="{bottom}" stroke="#000" '
                   f'stroke-opacity="0.12"/>')
        out.append(f'<text x="{px(t):.2f}" y="{bottom + 14}" text-anchor="middle">{_fmt(t)}</text>')
    for t in yax.ticks:
        out.append(f'<line x1="{left}" y1="{py(t):.2f}" x2="{right}" y2="{py(t):.2f}" stroke="#000" '
                   f'stroke-opacity="0.12"/>')
        out.append(f'<text x="{left - 5}" y="{py(t) + 4:.2f}" text-anchor="end">{_fmt(t)}</text>')
    out.append(f'<rect x="{left}" y="{top}" width="{right - left}" height="{bottom - top}" fill="none" '
               'stroke="#000" stroke-width="0.8"/>')
    out.append(f'<text x="{(left + right) / 2:.1f}" y="{H - 10}" text-anchor="middle">{esc(p.xlabel)}</text>')
    cy, lx = (top + bottom) / 2, x0 + 14
    out.append(f'<text x="{lx}" y="{cy:.1f}" text-anchor="middle" transform="rotate(-90 {lx} {cy:.1f})">'
               f"{esc(ylabel)}</text>")
    legend: list[tuple[str, str, str, tuple[str, str, float]]] = []
    for k, s in enumerate(p.series):
        color = COLORS[k % len(COLORS)]
        style = LINE_STYLES[k % len(LINE_STYLES)]
        shape, dash, r = style
        if s.lo is not None and s.hi is not None and any(h > lo for lo, h in zip(s.lo, s.hi, strict=True)):
            pts = [(x, lo, h) for x, lo, h in zip(s.x, s.lo, s.hi, strict=True) if ok(x, lo) and ok(x, h)]
            if len(pts) >= 2:
                ring = [f"{px(x):.2f},{py(h):.2f}" for x, _, h in pts]
                ring += [f"{px(x):.2f},{py(lo):.2f}" for x, lo, _ in reversed(pts)]
                out.append(f'<polygon points="{" ".join(ring)}" fill="{color}" fill-opacity="0.15"/>')
        pts = [(x, y) for x, y in zip(s.x, s.y, strict=True) if ok(x, y)]
        data = " ".join(f"{x!r},{y!r}" for x, y in pts)  # exact data values, for readers and tests
        dash_attr = f' stroke-dasharray="{dash}"' if dash else ""
        out.append(f'<polyline class="series" data-label="{esc(s.label or "")}" '
                   f'data-style="{shape} {dash} {r}" data-points="{data}" points="'
                   + " ".join(f"{px(x):.2f},{py(y):.2f}" for x, y in pts)
                   + f'" fill="none" stroke="{color}" stroke-width="1.3"{dash_attr}/>')
        out += [_marker(shape, px(x), py(y), r, color) for x, y in pts]
        if s.label is not None:
            legend.append((s.label, color, dash, style))
    if p.hline is not None and ok(xax.lo, p.hline[0]):
        y = py(p.hline[0])
        out.append(f'<line x1="{left}" y1="{y:.2f}" x2="{right}" y2="{y:.2f}" stroke="{COLORS[3]}" '
                   'stroke-dasharray="5,3" stroke-width="1"/>')
        legend.append((p.hline[1], COLORS[3], "5,3", ("", "5,3", 0.0)))
    if p.legend and legend:
        text_w = 6.0 * max(len(lab) for lab, *_ in legend)  # 10 px DejaVu Sans: about 6 px a character
        bx1 = right - 6
        bx0 = bx1 - (6 + 16 + 4 + text_w + 6)
        by0 = top + 6
        out.append(f'<rect x="{bx0:.1f}" y="{by0}" width="{bx1 - bx0:.1f}" height="{14 * len(legend) + 6}" '
                   'fill="white" fill-opacity="0.85" stroke="#ccc"/>')
        for j, (label, color, dash, (shape, _, r)) in enumerate(legend):
            yy = by0 + 10 + 14 * j
            dash_attr = f' stroke-dasharray="{dash}"' if dash else ""
            out.append(f'<line x1="{bx0 + 6:.1f}" y1="{yy}" x2="{bx0 + 22:.1f}" y2="{yy}" '
                       f'stroke="{color}" stroke-width="1.3"{dash_attr}/>')
            if shape:
                out.append(_marker(shape, bx0 + 14, yy, r, color))
            out.append(f'<text x="{bx0 + 26:.1f}" y="{yy + 4}" font-size="10">{esc(label)}</text>')
    out.append("</g>")
    return out


def data_points(svg: str) -> list[list[tuple[float, float]]]:
    """The (x, y) data of every drawn line of an SVG :func:`figure`, in drawing order (panel by
    panel, then line by line).

    Parameters
    ----------
    svg : str
        What :func:`figure` returned (or a file of it, read).
    """
    return [[tuple(float(v) for v in pair.split(",")) for pair in m.split()]  # type: ignore[misc]
            for m in re.findall(r'class="series"[^>]*? data-points="([^"]*)"', svg)]
