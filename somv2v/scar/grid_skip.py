"""How far each cell of a grid lies from the nearest solid cell: the empty-space skip of the two grid
marches (``specular._second_order``, ``raylaunch._launch``; issue 13).

Why: both marches visit a ray's cells one by one to find the first cell that holds a LiDAR surface,
and ~94 % of a link's cells hold none. A march step moves to a cell at most one cell away in each
axis (the DDA of ``_launch`` steps into a side neighbour; ``_second_order`` steps half a cell), so
from a cell whose chessboard distance to the nearest solid cell is D, the next D - 1 cells of a DDA
(2 D - 3 half-cell steps) cannot be solid. The marches skip those cells' tests, and so visit the
same solid cells in the same order: the layers are the same floats, bit for bit (the tests pass an
all-zero distance map, which skips nothing, as the plain march).

Compiled by each caller's ``_build`` (numba, nogil) with its kernels; the Python function is the
twin they use without numba.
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
