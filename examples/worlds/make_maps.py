#!/usr/bin/env python3
"""Writes the fuel maps the harder-world presets ship (ESRI ASCII grids, values multiply the
fire's spread rates; 0 is unburnable). Deterministic: rerun it and the files come back byte
for byte. Standard library only.

    python3 examples/worlds/make_maps.py

river-km2.asc   1000 x 1000 m in 10 m cells: a meandering river 24 m wide (fuel 0) from south
                to north near x = 520 m, a fast-burning dry-grass patch (2.0) around (250, 700),
                a slow wet meadow (0.5) at x 650-900, y 100-350, the rest 1.0.
river-small.asc  300 x 300 m in 5 m cells: a straight river 15 m wide (fuel 0) at x 150-165 m,
                a fast patch (2.0) around (80, 210), the rest 1.0.
"""
import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))


def write(name, cols, rows, cell, value):
    lines = [
        f"ncols        {cols}",
        f"nrows        {rows}",
        "xllcorner    0",
        "yllcorner    0",
        f"cellsize     {cell}",
        "NODATA_value -9999",
    ]
    for iy in reversed(range(rows)):  # north row first
        row = []
        for ix in range(cols):
            x, y = (ix + 0.5) * cell, (iy + 0.5) * cell
            v = value(x, y)
            row.append("0" if v == 0 else f"{v:g}")
        lines.append(" ".join(row))
    with open(os.path.join(HERE, name), "w") as f:
        f.write("\n".join(lines) + "\n")


def km2(x, y):
    river_x = 520.0 + 60.0 * math.sin(2.0 * math.pi * y / 700.0)
    if abs(x - river_x) < 12.0:
        return 0
    if math.hypot(x - 250.0, y - 700.0) < 150.0:
        return 2.0
    if 650.0 <= x <= 900.0 and 100.0 <= y <= 350.0:
        return 0.5
    return 1.0


def small(x, y):
    if 150.0 <= x < 165.0:
        return 0
    if math.hypot(x - 80.0, y - 210.0) < 50.0:
        return 2.0
    return 1.0


write("river-km2.asc", 100, 100, 10, km2)
write("river-small.asc", 60, 60, 5, small)
