"""How far each cell of a grid lies from the nearest solid cell: the empty-space skip of the
second-order march (``specular._second_order``, the ``specular2`` layer; issue 13).

Why: the march visits a reflected ray's cells in half-cell steps to find the first cells that hold
a LiDAR surface, and ~94 % of a link's cells hold none. A half-cell step moves the cell by at most
one in each axis, so from a cell whose chessboard distance to the nearest surface cell is D, the
next 2 D - 3 steps (one spare for rounding) cannot reach one: the march does not take them, and
visits the same surface cells in the same order, so the layer is the same floats, bit for bit (the
tests pass an all-zero map, which skips nothing, as the plain march). Measured on real frames:
0.77x the march's time, the map included (``benchmarks/bench_second_order_skip.py``).

Not used by the ray launch (``raylaunch._launch``): its DDA must take every step to stay on the
same float sums, and skipping only the steps' cell tests made it no faster (0.85 against 0.81 ms a
pair with the map, 2026-12-25), so it stays the plain march.

Compiled by specular's ``_build`` (numba, nogil) with its kernels; the Python function is the twin
used without numba.
"""
from __future__ import annotations

import numpy as np


def chessboard_distance(solid):
    """[g0, g1] int64: each cell's chessboard (8-neighbour) distance to the nearest True cell of
    ``solid`` (bool [g0, g1]); g0 + g1 everywhere when there is none. Two chamfer passes with the 3 x 3
    unit mask, exact for this metric."""
    g0, g1 = solid.shape
    far = g0 + g1
    d = np.empty((g0, g1), np.int64)
    for i in range(g0):
        for j in range(g1):
            if solid[i, j]:
                d[i, j] = 0
                continue
            v = far
            if i > 0:
                v = min(v, d[i - 1, j] + 1)
                if j > 0:
                    v = min(v, d[i - 1, j - 1] + 1)
                if j < g1 - 1:
                    v = min(v, d[i - 1, j + 1] + 1)
            if j > 0:
                v = min(v, d[i, j - 1] + 1)
            d[i, j] = v
    for i in range(g0 - 1, -1, -1):
        for j in range(g1 - 1, -1, -1):
            v = d[i, j]
            if i < g0 - 1:
                v = min(v, d[i + 1, j] + 1)
                if j > 0:
                    v = min(v, d[i + 1, j - 1] + 1)
                if j < g1 - 1:
                    v = min(v, d[i + 1, j + 1] + 1)
            if j < g1 - 1:
                v = min(v, d[i, j + 1] + 1)
            d[i, j] = v
    return d
