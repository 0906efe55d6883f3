"""A learning curve as an SVG file, with nothing but the standard library (the training
examples write one whether or not matplotlib is installed)."""

from __future__ import annotations

import html

COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"]


def nice_ticks(lo: float, hi: float, most: int = 6) -> list:
    """Ticks on round numbers (1, 2 or 5 times a power of ten apart) within [lo, hi]."""
    import math

    span = hi - lo
    raw = span / most
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    return [first + i * step for i in range(int((hi - first) / step) + 1)]


def write_svg(path: str, xs, series: dict, title: str, xlabel: str, ylabel: str,
              lines: dict | None = None, width: int = 640, height: int = 360) -> None:
    """Writes `series` ({label: ys}) against `xs` and horizontal reference `lines`
    ({label: y}) into `path`; the y axis starts at 0 for non-negative data."""
    xs = [float(x) for x in xs]
    ys_all = [float(y) for ys in series.values() for y in ys] + list((lines or {}).values())
    if not xs or not ys_all:
        raise ValueError("a curve needs points")
    left, right, top, bottom = 70, 20, 40, 50
    x0, x1 = min(xs), max(xs) if max(xs) > min(xs) else min(xs) + 1
    y0 = 0.0 if min(ys_all) >= 0 else min(ys_all)
    y1 = max(ys_all) * 1.1 if max(ys_all) > y0 else y0 + 1

    def px(x):
        return left + (x - x0) / (x1 - x0) * (width - left - right)

    def py(y):
        return height - bottom - (y - y0) / (y1 - y0) * (height - top - bottom)

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'font-family="sans-serif" font-size="12">',
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<text x="{width / 2}" y="22" text-anchor="middle" font-size="14">'
           f'{html.escape(title)}</text>',
           f'<line x1="{left}" y1="{py(y0)}" x2="{width - right}" y2="{py(y0)}" stroke="black"/>',
           f'<line x1="{left}" y1="{py(y0)}" x2="{left}" y2="{top}" stroke="black"/>']
    for y in nice_ticks(y0, y1):
        label = f"{y:,.0f}" if abs(y1 - y0) >= 10 else f"{y:.3g}"
        out.append(f'<text x="{left - 6}" y="{py(y) + 4}" text-anchor="end">{label}</text>')
    for x in sorted(set(xs)):
        out.append(f'<text x="{px(x)}" y="{height - bottom + 16}" text-anchor="middle">'
                   f'{x:g}</text>')
    out.append(f'<text x="{width / 2}" y="{height - 12}" text-anchor="middle">'
               f'{html.escape(xlabel)}</text>')
    out.append(f'<text x="16" y="{height / 2}" text-anchor="middle" '
               f'transform="rotate(-90 16 {height / 2})">{html.escape(ylabel)}</text>')
    legend = []
    for k, (label, y) in enumerate((lines or {}).items()):
        c = COLOURS[(k + 2) % len(COLOURS)]
        out.append(f'<line x1="{left}" y1="{py(y)}" x2="{width - right}" y2="{py(y)}" '
                   f'stroke="{c}" stroke-dasharray="4 3"/>')
        legend.append((label, c))
    for k, (label, ys) in enumerate(series.items()):
        c = COLOURS[k % len(COLOURS)]
        pts = " ".join(f"{px(x):.1f},{py(float(y)):.1f}" for x, y in zip(xs, ys))
        out.append(f'<polyline points="{pts}" fill="none" stroke="{c}" stroke-width="2"/>')
        legend.insert(k, (label, c))
    for k, (label, c) in enumerate(legend):
        y = height - bottom - 12 - 16 * (len(legend) - 1 - k)
        out.append(f'<rect x="{left + 10}" y="{y - 9}" width="14" height="3" fill="{c}"/>')
        out.append(f'<text x="{left + 30}" y="{y - 4}">{html.escape(label)}</text>')
    out.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(out))
