"""Shoot-and-bounce rays over a link's LiDAR surfaces: the ``sbr`` feature layer (issue 10).

Why: the label's scatterers are the vertices of the ray tracer's specular paths (depth <= 3,
``somv2v/world/scatterers.py``), and the LiDAR sees those surfaces. Measured on the reference
dataset's held-out validation scenes (high VTD, 150 links; /work/scratch/label_vs_lidar.py of the
session that added this layer): 91-97 % of the label's vertices fall on a LiDAR surface cell
(>= 3 points), and that cell's fitted surface normal matches the true reflection geometry with a
median |sin| residual of 0.007. The geometry is in the input; what the ``specular`` and
``specular2`` layers lack is the *path*: they score a mirror condition cell by cell, so every
far wall whose normal points near the Tx/Rx bisector lights up, and they stop at depth 2.

This layer traces the paths. In 2-D (a ground bounce does not move a path's horizontal
projection), ``SBR_RAYS`` rays leave Tx evenly in azimuth and march cell by cell (Amanatides-Woo)
over the feature grid. A ray reflects off the first surface cell whose fitted line (the
principal axis of its points, as ``specular.surface_stats``) it crosses inside the cell, with the
cell's normal, up to ``SBR_DEPTH`` times. Cells whose highest LiDAR point lies below
``SBR_HEIGHT_FRACTION`` of the lower antenna are transparent: a car body under the roof-mounted
antennas (the Tx's and Rx's own vehicles included, which the other vehicle's LiDAR sees) neither
reflects nor blocks. After each bounce, if the segment passes Rx closer than the reception radius
(max(``SBR_RECEPTION_M``, the ray spacing at that unfolded length)), the path is captured: each of
its vertex cells keeps, per depth, the smallest miss distance of the paths through it. Rays are
launched from Tx and from Rx into the same minimum (which does not depend on the order, so A->B
and B->A get the same layer bit for bit, as the label is reciprocal). The layer is the sum over
the depths of exp(-(miss / ``SBR_MISS_M``)^2): 0 to 3, 0 where no traced path has a vertex.

Alone, as a per-cell score pooled to the label grid (sum over the 8 x 8 sub-cells), it reached
ROC AUC 0.837 and recall 33.8 % at 1 % false alarms on those held-out scenes (200 links), where
the ``specular`` layer's maximum reached 0.866 / 17.4 % and ``specular2``'s 0.875 / 3.8 %
(``benchmarks/layer_roc.py``; without the height rule a prototype reached 18.4 %).

The launch loop is compiled by numba (nogil, so the scar node's feature threads overlap); numba is
a base dependency, and the Python twin (``_launch.py_func`` once compiled) exists to check it.
"""
from __future__ import annotations

import math
import threading

import numpy as np

from somv2v.scar.specular import MIN_POINTS, surface_stats  # a surface cell needs MIN_POINTS points

SBR_RAYS = 1440             # azimuths per source: 0.25 deg apart
SBR_DEPTH = 3               # reflections per path, as the label's ray tracing (rt_max_depth)
SBR_RECEPTION_M = 3.0       # reception radius floor (m): LiDAR normals and wall offsets err by ~1 m at depth 3
SBR_MISS_M = 1.0            # a vertex cell's score falls to 1/e at this miss distance (m)
SBR_HEIGHT_FRACTION = 0.9   # a cell reflects or blocks when its top is above this share of the lower antenna
SBR_SOURCE_CLEAR_M = 2.5    # the first segment ignores surfaces this close to its source (its own roof edge)

AVAILABLE = False
_LOCK = threading.Lock()


def _launch(n, hz, zthr, mx, my, theta, box, sx, sy, tx, ty, n_rays, max_depth, min_points, clear_src,
            recv_m, out):
    """Rays from (sx, sy) to the receiver (tx, ty): each captured path's miss distance (m) lowers
    ``out`` [depth - 1, a, b] of its vertex cells (initialised high) where it is smaller."""
    g = n.shape[0]
    cw = (box[2] - box[0]) / g
    ch = (box[3] - box[1]) / g
    va = np.zeros(max_depth, np.int64)
    vb = np.zeros(max_depth, np.int64)
    for k in range(n_rays):
        ang = 2.0 * math.pi * (k + 0.5) / n_rays
        dx = math.cos(ang)
        dy = math.sin(ang)
        px = sx
        py = sy
        plen = 0.0
        depth = 0
        la = -100
        lb = -100
        while True:
            ia = int(math.floor((px - box[0]) / cw))
            ib = int(math.floor((py - box[1]) / ch))
            stepa = 1 if dx > 0 else -1
            stepb = 1 if dy > 0 else -1
            tda = 1e30
            tma = 1e30
            tdb = 1e30
            tmb = 1e30
            if abs(dx) > 1e-12:
                tda = cw / abs(dx)
                tma = ((ia + 1 if dx > 0 else ia) * cw + box[0] - px) / dx
            if abs(dy) > 1e-12:
                tdb = ch / abs(dy)
                tmb = ((ib + 1 if dy > 0 else ib) * ch + box[1] - py) / dy
            hit = False
            qx = 0.0
            qy = 0.0
            tq = 0.0
            for _ in range(8 * g):
                if ia >= 0 and ib >= 0 and ia < g and ib < g:
                    if n[ia, ib] >= min_points and hz[ia, ib] >= zthr and (abs(ia - la) > 1 or abs(ib - lb) > 1):
                        th = theta[ia, ib]
                        nx = -math.sin(th)
                        ny = math.cos(th)
                        dn = dx * nx + dy * ny
                        if abs(dn) > 1e-3:
                            # where the ray crosses the cell's fitted surface line
                            t = ((mx[ia, ib] - px) * nx + (my[ia, ib] - py) * ny) / dn
                            if t > 1e-6 and not (depth == 0 and t < clear_src):
                                fa = (px + t * dx - box[0]) / cw - ia
                                fb = (py + t * dy - box[1]) / ch - ib
                                if fa > -0.5 and fa < 1.5 and fb > -0.5 and fb < 1.5:
                                    hit = True
                                    qx = px + t * dx
                                    qy = py + t * dy
                                    tq = t
                                    break
                elif (ia < 0 and dx < 0) or (ia >= g and dx > 0) or (ib < 0 and dy < 0) or (ib >= g and dy > 0):
                    break  # outside the grid and leaving it
                if tma < tmb:
                    tma += tda
                    ia += stepa
                else:
                    tmb += tdb
                    ib += stepb
            seg = tq if hit else 1e30
            if depth >= 1:
                wx = tx - px
                wy = ty - py
                tr = wx * dx + wy * dy
                if tr > 0 and tr < seg:
                    e = abs(wx * dy - wy * dx)
                    if e < max(recv_m, (plen + tr) * math.pi / n_rays):
                        for v in range(depth):
                            if e < out[depth - 1, va[v], vb[v]]:
                                out[depth - 1, va[v], vb[v]] = e
            if not hit or depth >= max_depth:
                break
            th = theta[ia, ib]
            nx = -math.sin(th)
            ny = math.cos(th)
            kd = dx * nx + dy * ny
            dx = dx - 2.0 * kd * nx
            dy = dy - 2.0 * kd * ny
            plen += tq
            px = qx
            py = qy
            va[depth] = ia
            vb[depth] = ib
            depth += 1
            la = ia
            lb = ib


def _max_height(xs, ys, zs, box, g, hz):
    """Per-cell highest z [g*g] (``features.cell_index``'s rule; cells without points keep -inf)."""
    kx = g / (box[2] - box[0])
    ky = g / (box[3] - box[1])
    for i in range(xs.shape[0]):
        ux = (xs[i] - box[0]) * kx
        uy = (ys[i] - box[1]) * ky
        if ux >= 0 and ux <= g and uy >= 0 and uy <= g:
            c = min(int(ux), g - 1) * g + min(int(uy), g - 1)
            if zs[i] > hz[c]:
                hz[c] = zs[i]


def _sbr_grid(n, hz, zthr, mx, my, theta, box, tx0, tx1, rx0, rx1, n_rays, max_depth, min_points, clear_src,
              recv_m, miss_m, out):
    """The layer into ``out`` [g, g]: rays from Tx and from Rx into one per-depth minimum miss distance
    (a minimum does not depend on the order: A->B == B->A exactly), then the sum over the depths, in
    depth order, of exp(-(miss / miss_m)^2). Cells with fewer than ``min_points`` points are never
    read, so their NaN surface statistics need no cleaning."""
    g = n.shape[0]
    miss = np.full((max_depth, g, g), np.inf)
    _launch(n, hz, zthr, mx, my, theta, box, tx0, tx1, rx0, rx1, n_rays, max_depth, min_points, clear_src, recv_m, miss)
    _launch(n, hz, zthr, mx, my, theta, box, rx0, rx1, tx0, tx1, n_rays, max_depth, min_points, clear_src, recv_m, miss)
    for i in range(g):
        for j in range(g):
            acc = 0.0
            for d in range(max_depth):
                q = miss[d, i, j] / miss_m
                acc += math.exp(-(q * q))
            out[i, j] = acc


def sbr_layer(points, box, tx, rx, g: int, surface=None) -> np.ndarray:
    """The ``sbr`` layer [g, g] float64 of one link from its valid points (float32 as the point store
    keeps them); ``surface``: ``specular.surface_stats`` of the same points, when already computed.
    Everything after the surface statistics is compiled and runs without the GIL."""
    if not AVAILABLE:
        warm_up()
    pts = np.asarray(points, np.float32).reshape(-1, 3).astype(np.float64)
    box = np.asarray(box, np.float64)
    n, mx, my, theta = surface if surface is not None else surface_stats(pts, box, g)
    hz = np.full(g * g, -np.inf)
    _max_height(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), np.ascontiguousarray(pts[:, 2]),
                box, g, hz)
    c = lambda a: np.ascontiguousarray(np.asarray(a, np.float64).reshape(g, g))  # noqa: E731
    out = np.empty((g, g))
    _sbr_grid(c(n), hz.reshape(g, g), SBR_HEIGHT_FRACTION * min(float(tx[2]), float(rx[2])), c(mx), c(my), c(theta),
              box, float(tx[0]), float(tx[1]), float(rx[0]), float(rx[1]), SBR_RAYS, SBR_DEPTH, float(MIN_POINTS),
              SBR_SOURCE_CLEAR_M, SBR_RECEPTION_M, SBR_MISS_M, out)
    return out


def warm_up(background: bool = False, after=None) -> bool:
    """Compile (or load from numba's cache) the launch loop; False without numba (``somv2v.jit``)."""
    from somv2v.jit import compile_once
    return compile_once(_LOCK, lambda: AVAILABLE, _build, "sbr-kernel-warm-up", background, after)


def _build(jit) -> None:
    global AVAILABLE, _launch, _max_height, _sbr_grid
    k, mh = jit(_launch), jit(_max_height)
    z = np.zeros((4, 4))
    box = np.array([0.0, 0.0, 4.0, 4.0])
    k(z, z, 1.0, z, z, z, box, 0.5, 0.5, 3.5, 3.5, 8, 3, 3.0, 2.5, 3.0, np.full((3, 4, 4), np.inf))
    mh(np.array([1.0]), np.array([1.0]), np.array([1.0]), box, 4, np.full(16, -np.inf))
    _launch, _max_height = k, mh  # before jit(_sbr_grid): it binds the compiled _launch
    sg = jit(_sbr_grid)
    sg(z, z, 1.0, z, z, z, box, 0.5, 0.5, 3.5, 3.5, 8, 3, 3.0, 2.5, 3.0, 1.0, np.zeros((4, 4)))
    _sbr_grid = sg
    AVAILABLE = True
