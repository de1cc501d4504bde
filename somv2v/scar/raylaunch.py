"""Shoot-and-bounce rays over a link's LiDAR surfaces: the ``sbr`` and ``sbr_image`` feature layers (issue 10).

Why: the label's scatterers are the vertices of the ray tracer's specular paths (depth <= 3,
``somv2v/world/scatterers.py``), and the LiDAR sees those surfaces. Measured on the reference
dataset's held-out validation scenes (high VTD, 150 links; ``benchmarks/label_vertices_on_lidar.py``):
91-97 % of the label's vertices fall on a LiDAR surface cell (>= 3 points), and that cell's fitted
surface normal matches the true reflection geometry with a median |sin| residual of 0.007. The
geometry is in the input; what the ``specular`` and ``specular2`` layers lack is the *path*: they
score a mirror condition cell by cell, so every far wall whose normal points near the Tx/Rx
bisector lights up, and they stop at depth 2.

``sbr`` traces the paths. In 2-D (a ground bounce does not move a path's horizontal projection),
``SBR_RAYS`` rays leave Tx evenly in azimuth and march cell by cell (Amanatides-Woo) over the
feature grid. A ray reflects off the first *solid* surface cell whose fitted line (the principal
axis of its points, as ``specular.surface_stats``) it crosses inside the cell, with the cell's
normal, up to ``SBR_DEPTH`` times. A cell is solid when its LiDAR points span the band of the
antennas' heights: its highest point above ``SBR_HEIGHT_FRACTION`` of the lower antenna (a car
body under the roof-mounted antennas, the Tx's and Rx's own vehicles included, is not) and its
lowest below the higher antenna + ``SBR_BAND_TOP_M`` (a tree crown over the street is not: the
ray tracer's paths pass under it). After each bounce, if the segment passes Rx closer than the
reception radius (max(``SBR_RECEPTION_M``, the ray spacing at that unfolded length)), the path is
captured: each of its vertex cells keeps, per depth, the smallest miss distance of the paths
through it. Rays are launched from Tx and from Rx into the same minimum (which does not depend on
the order, so A->B and B->A get the same layer bit for bit, as the label is reciprocal). The layer
is the sum over the depths of exp(-(miss / ``SBR_MISS_M``)^2): 0 to 3, 0 where no traced path has
a vertex.

``sbr_image`` makes the captured paths exact. A miss of a few metres lets a whole wall light up;
the ray tracer's paths are exact image-method solutions. Every distinct sequence of vertex cells
that a ray brought within ``IMAGE_RECEPTION_M`` of the other antenna is solved by the image method
on its cells' fitted lines (the source mirrored across each line in turn, then the vertices found
back from the other antenna). The path is kept when each vertex lies on a solid cell of the 3 x 3
around it, turned within 10 degrees of its sequence cell and within half a cell of that cell's
line. Each kept path adds 1 at each vertex's cell, 1 + ``IMAGE_OWN_CELL_BONUS`` when every vertex
passes on its own cell (a vertex just past a wall's end passes only on its neighbour, and the ray
tracer has no such path): the layer counts how many traced sequences agree on a vertex there, and
how well. The solved path's visibility is not checked again: on the held-out
validation scenes a visibility check lost more true vertices than false ones (recall at 1 % false
alarms 55.2 against 58.3 %). Sequences are solved from the lexicographically smaller antenna, so
A->B and B->A stay equal bit for bit.

Alone, as per-cell scores pooled to the label grid (sum over the 8 x 8 sub-cells), on 200 held-out
validation links per VTD (``benchmarks/layer_roc.py``, JSON in ``docs/scar/diagnostics/``), recall
at 1 % false alarms (high / medium / low VTD):

- ``sbr_image``: 61.0 / 62.3 / 66.4 % (58.3 / 61.0 / 65.3 % with every kept vertex counting 1);
- ``sbr``: 52.3 / 52.6 / 54.9 %. With the height rule's lower bound only (no tree-crown rule),
  33.8 / 33.1 % (high / medium). With no height rule, a prototype reached 18.4 % (high);
- ``specular``: 24.0 / 24.8 / 24.5 %; ``specular2``: 8.1 / 8.8 / 10.0 %.

Where the missing recall went, before the crown rule: of the label's first-order paths whose
vertex lies on a solid LiDAR cell, 39 % were not captured by the launch, and 88 of those 92 were
stopped by a cell 4-6 m tall that the true path passes under (the tree crowns).

``sbr_low`` is the same image-method layer from a second launch, in which a cell also reflects
(and blocks) when its points reach ``LOW_TOP_M`` but not the first launch's height: car bodies and
low walls under the roof-mounted antennas. Only the sequences with a vertex cell on such a low
surface are solved, so the layer holds what the first launch passes over: the label's paths that
bounce off a car's side (and the ground). Its own input channel: merged into ``sbr_image``, those
paths ranked below the walls' (recall at 1 % false alarms 61.0 -> 60.0 %, ``docs/scar/README.md``).

The kernels are compiled by numba (nogil, so the scar node's feature threads overlap); numba is a
base dependency, and the Python twins (``py_func`` once compiled) exist to check them. On the live
path the surface sums come from ``specular.link_layers``' pass and the heights from the clouds' own
columns (``sbr_layers_of_clouds``): no points are gathered.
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
SBR_BAND_TOP_M = 0.5        # ... and its lowest point below the higher antenna + this (m): not a tree crown overhead
SBR_SOURCE_CLEAR_M = 2.5    # the first segment ignores surfaces this close to its source (its own roof edge)
# sbr_image: the launch's captured cell sequences solved exactly (image method) on the cells' surface lines
IMAGE_RECEPTION_M = 10.0    # a sequence is a candidate when its ray passes this close (the refinement then decides)
IMAGE_ANGLE_SIN = math.sin(math.radians(10.0))  # a vertex's landing cell is turned within 10 deg of its line's
IMAGE_LINE_CELLS = 0.5      # ... and the vertex lies within half a cell (+ 0.1 m) of that cell's line
IMAGE_OWN_CELL_BONUS = 3.0  # a path whose every vertex passes on its own cell counts 1 + this (chosen on validation)
LOW_TOP_M = 0.5             # sbr_low: a cell whose points reach this high (m) reflects too (car bodies, low walls)
RAY_LAYERS = ("sbr", "sbr_image", "sbr_low")  # the layers of the VR's points (one launch gives the first two)
WIDE_MARGIN = 0.5           # sbr_wide: the launch grid reaches this share of the box past each of its sides
# the wide launches' layers: (share of the box added past each side, rays per source, which layer of the launch,
# feature cells a side per launch cell)
WIDE_LAYERS = {"sbr_wide": (WIDE_MARGIN, SBR_RAYS, "sbr_image", 1), "sbr_wide_rays": (WIDE_MARGIN, SBR_RAYS, "sbr", 1),
               # issue 13: half the rays over half the margin, 2.2x cheaper to launch (bench_wide_layer.py --sweep)
               "sbr_wide_fast": (0.25, SBR_RAYS // 2, "sbr_image", 1),
               # issue 10: sbr_wide's margin (what it gained over sbr_wide_fast: walls outside the quarter) with
               # half its rays; the launch costs 6.6 against 12.2 and 5.6 ms a frame (bench_wide_layer_sweep.txt)
               "sbr_wide_halfrays": (WIDE_MARGIN, SBR_RAYS // 2, "sbr_image", 1),
               # issue 10: sbr_wide's margin on cells twice as long a side (a quarter as many): the launch's cost
               # goes with the cells a ray crosses and the cells' statistics with their number, so the half-box
               # reach costs less than sbr_wide_fast's quarter; each launch cell's score is its 2 x 2 feature cells'
               "sbr_wide_coarse": (WIDE_MARGIN, SBR_RAYS, "sbr_image", 2),
               "sbr_wide_coarse_fast": (WIDE_MARGIN, SBR_RAYS // 2, "sbr_image", 2)}
KEY_BITS = 16               # bits per vertex cell in a sequence key (grids up to 255 x 255, 3 vertices)

AVAILABLE = False
_LOCK = threading.Lock()


def _launch(refl, nxs, nys, mx, my, box, sx, sy, tx, ty, n_rays, max_depth, clear_src,
            recv_m, out, recv_key, rev, keys, nkeys, full_march):
    """Rays from (sx, sy) to the receiver (tx, ty): each captured path's miss distance (m) lowers
    ``out`` [depth - 1, a, b] of its vertex cells (initialised high) where it is smaller. A path that
    passes within ``recv_key`` (m) also appends its vertex cells to ``keys`` (``_path_key``; reversed
    when ``rev``; ``nkeys[0]`` counts them, up to the buffer's size; a 0-size buffer records none).
    refl: the cells that reflect and block; nxs, nys: their surface normals.

    The segment after the last bounce is only marched as far as it matters (``full_march`` False; issue
    13): its hit decides nothing but whether it blocks the way to the receiver, so it is not marched
    when the path cannot be captured (the receiver behind it or out of reach), and it stops once the
    cell it enters lies more than ``reach`` past the receiver's foot: a hit in a cell is a crossing
    within the 2 x 2 cells around it, so no later hit can come before the foot. The same misses and
    keys come out as with the whole march (``full_march`` True, kept for the test that says so)."""
    g = refl.shape[0]
    cw = (box[2] - box[0]) / g
    ch = (box[3] - box[1]) / g
    reach = 2.0 * math.sqrt(cw * cw + ch * ch)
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
            stop_at = 1e300
            if depth >= max_depth and not full_march:
                wx = tx - px
                wy = ty - py
                tr = wx * dx + wy * dy
                e = abs(wx * dy - wy * dx)
                spread = (plen + tr) * math.pi / n_rays
                if tr <= 0 or not (e < max(recv_m, spread) or
                                   (e < max(recv_key, spread) and nkeys[0] < keys.shape[0])):
                    break  # this segment cannot be captured: what it hits changes nothing
                stop_at = tr + reach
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
            t_in = 0.0  # where the ray entered the current cell
            for _ in range(8 * g):
                if t_in > stop_at:
                    break  # past the receiver's foot by more than a hit's reach: no hit before it
                if ia >= 0 and ib >= 0 and ia < g and ib < g:
                    if refl[ia, ib] and (abs(ia - la) > 1 or abs(ib - lb) > 1):
                        nx = nxs[ia, ib]
                        ny = nys[ia, ib]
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
                    t_in = tma
                    tma += tda
                    ia += stepa
                else:
                    t_in = tmb
                    tmb += tdb
                    ib += stepb
            seg = tq if hit else 1e30
            if depth >= 1:
                wx = tx - px
                wy = ty - py
                tr = wx * dx + wy * dy
                if tr > 0 and tr < seg:
                    e = abs(wx * dy - wy * dx)
                    spread = (plen + tr) * math.pi / n_rays
                    if e < max(recv_m, spread):
                        for v in range(depth):
                            if e < out[depth - 1, va[v], vb[v]]:
                                out[depth - 1, va[v], vb[v]] = e
                    if e < max(recv_key, spread) and nkeys[0] < keys.shape[0]:
                        key = 0
                        for v in range(depth):
                            c = va[depth - 1 - v if rev else v] * g + vb[depth - 1 - v if rev else v]
                            key += (c + 1) << (KEY_BITS * v)
                        keys[nkeys[0]] = key
                        nkeys[0] += 1
            if not hit or depth >= max_depth:
                break
            nx = nxs[ia, ib]
            ny = nys[ia, ib]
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


def _heights(xs, ys, zs, mask, to32, box, g, top, bottom):
    """Per-cell highest and lowest z [g*g] of the points where ``mask`` (``features.cell_index``'s
    rule; cells without points keep -inf / +inf). to32: each coordinate through float32 first (the
    live node's float64 columns), as ``specular._surface_sums``."""
    kx = g / (box[2] - box[0])
    ky = g / (box[3] - box[1])
    for i in range(xs.shape[0]):
        if not mask[i]:
            continue
        x, y, z = xs[i], ys[i], zs[i]
        if to32:
            x, y, z = np.float64(np.float32(x)), np.float64(np.float32(y)), np.float64(np.float32(z))
        ux = (x - box[0]) * kx
        uy = (y - box[1]) * ky
        if ux >= 0 and ux <= g and uy >= 0 and uy <= g:
            c = min(int(ux), g - 1) * g + min(int(uy), g - 1)
            if z > top[c]:
                top[c] = z
            if z < bottom[c]:
                bottom[c] = z


def _refine(refl, mx, my, theta, box, s0, s1, e0, e1, keys, ang_tol, line_tol, own_bonus, need, out):
    """Each distinct vertex-cell sequence (``keys``, in source-to-end order) solved by the image method
    on its cells' fitted surface lines, from (s0, s1) to (e0, e1): the path is kept when every vertex
    lands, within ``line_tol`` cells (+ 0.1 m) of its line, on a reflecting cell of the 3 x 3 around it
    whose normal is within ``ang_tol`` (|sin|) of the sequence cell's; each kept vertex adds 1 to
    ``out`` [g, g] at the cell that holds it, and ``own_bonus`` more when every vertex of the path passes
    on its own cell (not only on a neighbour's: a vertex just past a wall's end passes on the neighbour).
    ``need`` [g, g] bool (not 0-size): only sequences with at least one cell in ``need`` are solved
    (the ``sbr_low`` layer: paths that bounce off a surface lower than the antennas)."""
    g = refl.shape[0]
    want_need = need.shape[0] > 0
    cw = (box[2] - box[0]) / g
    ch = (box[3] - box[1]) / g
    tol_m = line_tol * max(cw, ch) + 0.1
    mask = (1 << KEY_BITS) - 1
    ca = np.zeros(3, np.int64)
    cb = np.zeros(3, np.int64)
    imx = np.zeros(4)
    imy = np.zeros(4)
    vx = np.zeros(3)
    vy = np.zeros(3)
    for key in keys:
        depth = 0
        while depth < 3 and (key >> (KEY_BITS * depth)) & mask:
            c = ((key >> (KEY_BITS * depth)) & mask) - 1
            ca[depth] = c // g
            cb[depth] = c % g
            depth += 1
        if want_need:
            hit = False
            for j in range(depth):
                if need[ca[j], cb[j]]:
                    hit = True
            if not hit:
                continue
        # images of the source across the lines, in order
        imx[0] = s0
        imy[0] = s1
        for j in range(depth):
            th = theta[ca[j], cb[j]]
            nx = -math.sin(th)
            ny = math.cos(th)
            q = (imx[j] - mx[ca[j], cb[j]]) * nx + (imy[j] - my[ca[j], cb[j]]) * ny
            imx[j + 1] = imx[j] - 2.0 * q * nx
            imy[j + 1] = imy[j] - 2.0 * q * ny
        # back from the end: each vertex where the segment to the current target crosses its line
        px = e0
        py = e1
        good = True
        for j in range(depth - 1, -1, -1):
            th = theta[ca[j], cb[j]]
            nx = -math.sin(th)
            ny = math.cos(th)
            dx = px - imx[j + 1]
            dy = py - imy[j + 1]
            den = dx * nx + dy * ny
            if abs(den) < 1e-9:
                good = False
                break
            u = ((mx[ca[j], cb[j]] - imx[j + 1]) * nx + (my[ca[j], cb[j]] - imy[j + 1]) * ny) / den
            if not (u > 1e-6 and u < 1.0 - 1e-6):
                good = False
                break
            px = imx[j + 1] + u * dx
            py = imy[j + 1] + u * dy
            vx[j] = px
            vy[j] = py
        if not good:
            continue
        # each vertex must sit on the LiDAR's surface, turned as the sequence cell it came from;
        # ``own`` counts the vertices whose own cell passes (not only a neighbour's)
        own = 0
        for j in range(depth):
            a = int(math.floor((vx[j] - box[0]) / cw))
            b = int(math.floor((vy[j] - box[1]) / ch))
            th = theta[ca[j], cb[j]]
            found = False
            for aa in range(a - 1, a + 2):
                for bb in range(b - 1, b + 2):
                    if aa >= 0 and bb >= 0 and aa < g and bb < g and refl[aa, bb]:
                        t2 = theta[aa, bb]
                        if abs(math.sin(t2 - th)) <= ang_tol:
                            dl = abs(-(vx[j] - mx[aa, bb]) * math.sin(t2) + (vy[j] - my[aa, bb]) * math.cos(t2))
                            if dl < tol_m:
                                found = True
                                if aa == a and bb == b:
                                    own += 1
            if not found:
                good = False
                break
        if not good:
            continue
        w = 1.0 + (own_bonus if own == depth else 0.0)
        for j in range(depth):
            a = min(max(int(math.floor((vx[j] - box[0]) / cw)), 0), g - 1)
            b = min(max(int(math.floor((vy[j] - box[1]) / ch)), 0), g - 1)
            out[a, b] += w


def _reflectors(n, hz, zthr, theta, min_points):
    """Once per link: which cells reflect (and block), and their normals (the march reads them per step)."""
    g = n.shape[0]
    refl = np.zeros((g, g), np.bool_)
    nxs = np.zeros((g, g))
    nys = np.zeros((g, g))
    for i in range(g):
        for j in range(g):
            if n[i, j] >= min_points and hz[i, j] >= zthr:
                refl[i, j] = True
                nxs[i, j] = -math.sin(theta[i, j])
                nys[i, j] = math.cos(theta[i, j])
    return refl, nxs, nys


def _sbr_grid(n, hz, zthr, mx, my, theta, box, tx0, tx1, rx0, rx1, n_rays, max_depth, min_points, clear_src,
              recv_m, miss_m, out, recv_key, ang_tol, line_tol, own_bonus, need, img):
    """The ``sbr`` layer into ``out`` [g, g]: rays from Tx and from Rx into one per-depth minimum miss
    distance (a minimum does not depend on the order: A->B == B->A exactly), then the sum over the
    depths, in depth order, of exp(-(miss / miss_m)^2). With ``img`` [g, g] (not 0-size), the
    ``sbr_image`` layer into it: the distinct vertex-cell sequences of both launches, written from the
    lexicographically smaller antenna (so A->B and B->A solve the same sequences the same way), refined
    by ``_refine`` (with ``need``, as it says). Cells with fewer than ``min_points`` points are never
    read, so their NaN surface statistics need no cleaning."""
    g = n.shape[0]
    refl, nxs, nys = _reflectors(n, hz, zthr, theta, min_points)
    miss = np.full((max_depth, g, g), np.inf)
    want = img.shape[0] > 0
    keys = np.zeros(2 * n_rays * max_depth if want else 0, np.int64)
    nk = np.zeros(1, np.int64)
    tx_first = tx0 < rx0 or (tx0 == rx0 and tx1 <= rx1)
    _launch(refl, nxs, nys, mx, my, box, tx0, tx1, rx0, rx1, n_rays, max_depth, clear_src, recv_m,
            miss, recv_key, not tx_first, keys, nk, False)
    _launch(refl, nxs, nys, mx, my, box, rx0, rx1, tx0, tx1, n_rays, max_depth, clear_src, recv_m,
            miss, recv_key, tx_first, keys, nk, False)
    for i in range(g):
        for j in range(g):
            acc = 0.0
            for d in range(max_depth):
                if miss[d, i, j] < np.inf:  # exp(-inf) adds 0.0: skipped (most cells), the same sum
                    q = miss[d, i, j] / miss_m
                    acc += math.exp(-(q * q))
            out[i, j] = acc
    if want:
        img[:, :] = 0.0
        u = np.unique(keys[:nk[0]])
        if tx_first:
            _refine(refl, mx, my, theta, box, tx0, tx1, rx0, rx1, u, ang_tol, line_tol, own_bonus, need, img)
        else:
            _refine(refl, mx, my, theta, box, rx0, rx1, tx0, tx1, u, ang_tol, line_tol, own_bonus, need, img)


def sbr_layers(points, box, tx, rx, g: int, names=("sbr",)) -> dict:
    """The ``sbr`` and/or ``sbr_image`` layers ({name: [g, g] float64}) of one link from its valid
    points (float32 as the point store keeps them), from one launch."""
    box = np.asarray(box, np.float64)
    return _layers(*_point_surfaces(points, box, g), box, tx, rx, g, names)


def _point_surfaces(points, box, g: int):
    """(surface statistics, per-cell top, per-cell bottom) of ``points`` [M, 3] (through float32, as the
    point store keeps them) on the g x g grid of ``box`` (float64)."""
    pts = np.asarray(points, np.float32).reshape(-1, 3).astype(np.float64)
    if not AVAILABLE:
        warm_up()
    top, bottom = np.full(g * g, -np.inf), np.full(g * g, np.inf)
    _heights(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), np.ascontiguousarray(pts[:, 2]),
             np.ones(len(pts), np.bool_), False, box, g, top, bottom)
    return surface_stats(pts, box, g), top, bottom


def launch_inputs(points, box, tx, rx, g: int) -> tuple:
    """(refl, nxs, nys, mx, my) [g, g]: what ``_launch`` reads for the first launch over ``points`` in ``box``,
    made as ``sbr_layers`` makes them; for the tests and benchmarks that call the launch directly (``launch``)."""
    box = np.asarray(box, np.float64)
    n, mx, my, theta, solid, lo = _launch_grids(*_point_surfaces(points, box, g), tx, rx, g)
    return (*_reflectors(n, solid, lo, theta, float(MIN_POINTS)), mx, my)


def launch(inputs, box, source, target, full_march: bool = False, rev: bool = False, n_rays: int = SBR_RAYS):
    """(per-depth miss distances [SBR_DEPTH, g, g], captured sequence keys) of one launch from ``source`` to
    ``target`` on ``launch_inputs``: ``_launch`` as ``_sbr_grid`` calls it (``full_march``: the whole last segment)."""
    refl, nxs, nys, mx, my = inputs
    g = refl.shape[0]
    miss = np.full((SBR_DEPTH, g, g), np.inf)
    keys, nk = np.zeros(n_rays * SBR_DEPTH, np.int64), np.zeros(1, np.int64)
    _launch(refl, nxs, nys, mx, my, np.asarray(box, np.float64), float(source[0]), float(source[1]),
            float(target[0]), float(target[1]), n_rays, SBR_DEPTH, SBR_SOURCE_CLEAR_M, SBR_RECEPTION_M, miss,
            IMAGE_RECEPTION_M, rev, keys, nk, full_march)
    return miss, keys[:nk[0]].copy()


def sbr_layers_of_clouds(clouds, sums, box, tx, rx, g: int, names) -> dict:
    """``sbr_layers`` of the masked points of ``clouds`` ((x, y, mask, z) float64 columns, as
    ``specular.link_layers`` takes them), with the surface sums that ``link_layers`` already made:
    no points are gathered, and the same floats come out as from the gathered float32 points."""
    box = np.asarray(box, np.float32).astype(np.float64)
    if not AVAILABLE:
        warm_up()
    top, bottom = np.full(g * g, -np.inf), np.full(g * g, np.inf)
    for x, y, m, z in clouds:
        _heights(x, y, z, m, True, box, g, top, bottom)
    return _layers(surface_cells(*sums), top, bottom, box, np.asarray(tx, np.float32), np.asarray(rx, np.float32),
                   g, names)


def surface_cells(n, sx, sy, sxx, syy, sxy):
    """``specular.stats_from_sums`` on the cells with ``MIN_POINTS`` points, NaN on the others: the launch
    and the refinement read only those (issue 13: on the wide grid, 6 % of its 25,600 cells). The same
    numpy arithmetic on the same cells, so the same floats where they are read."""
    from somv2v.scar.specular import stats_from_sums
    k = np.flatnonzero(n >= MIN_POINTS)
    mx, my, theta = np.full(n.shape, np.nan), np.full(n.shape, np.nan), np.full(n.shape, np.nan)
    _, mx[k], my[k], theta[k] = stats_from_sums(n[k], sx[k], sy[k], sxx[k], syy[k], sxy[k])
    return n, mx, my, theta


def solid_heights(top, bottom, tx, rx):
    """(per-cell top where the cell can stand in a path's way, else -inf; the height that top must
    reach): a cell stands in the way when its points reach from below the band of the antennas'
    heights to above it. A wall does; a car body under the antennas and a tree crown over them do not."""
    lo = SBR_HEIGHT_FRACTION * min(float(tx[2]), float(rx[2]))
    return np.where(bottom <= max(float(tx[2]), float(rx[2])) + SBR_BAND_TOP_M, top, -np.inf), lo


def _launch_grids(surface, top, bottom, tx, rx, g):
    """(n, mx, my, theta, solid, lo): the launch's per-cell inputs as contiguous [g, g] float64, and the
    height a solid cell's top must reach (``solid_heights``)."""
    n, mx, my, theta = surface
    solid, lo = solid_heights(top, bottom, tx, rx)
    c = lambda a: np.ascontiguousarray(np.asarray(a, np.float64).reshape(g, g))  # noqa: E731
    return c(n), c(mx), c(my), c(theta), solid.reshape(g, g), lo


def _layers(surface, top, bottom, box, tx, rx, g, names, n_rays=SBR_RAYS) -> dict:
    """Everything after the surface statistics and heights: compiled, without the GIL. One launch
    gives ``sbr`` and ``sbr_image``; ``sbr_low`` takes a second one, in which the low cells reflect."""
    n, mx, my, theta, solid, lo = _launch_grids(surface, top, bottom, tx, rx, g)
    geo = (box, float(tx[0]), float(tx[1]), float(rx[0]), float(rx[1]), int(n_rays), SBR_DEPTH, float(MIN_POINTS),
           SBR_SOURCE_CLEAR_M, SBR_RECEPTION_M, SBR_MISS_M)
    tol = (IMAGE_RECEPTION_M, IMAGE_ANGLE_SIN, IMAGE_LINE_CELLS, IMAGE_OWN_CELL_BONUS)
    out = {}
    if "sbr" in names or "sbr_image" in names:
        sbr = np.empty((g, g))
        img = np.empty((g, g) if "sbr_image" in names else (0, 0))
        _sbr_grid(n, solid, lo, mx, my, theta, *geo, sbr, *tol, np.zeros((0, 0), np.bool_), img)
        out.update(sbr=sbr, sbr_image=img)
    if "sbr_low" in names:
        # Why: the label's paths that bounce off a car's side (and the ground) have a vertex on a
        # cell lower than the antennas, which the first launch lets rays pass over. This launch lets
        # those cells reflect (and block) too, and keeps only the solved paths through one of them,
        # so the layer adds what the first one cannot have. Its own channel, not merged into
        # sbr_image: merged, they ranked below the walls' paths (docs/scar/README.md).
        need = (n >= MIN_POINTS) & (solid >= LOW_TOP_M) & ~(solid >= lo)
        img = np.empty((g, g))
        _sbr_grid(n, solid, LOW_TOP_M, mx, my, theta, *geo, np.empty((g, g)), *tol, need, img)
        out["sbr_low"] = img
    return {x: out[x] for x in names}


def wide_box(box, g: int, margin: float = WIDE_MARGIN):
    """(the box grown by ``margin`` of its size past each side, whole cells of the same size; the cells added
    on each side): the ``sbr_wide`` launch grid is (g + 2 m) x (g + 2 m) with the box's g x g in its middle."""
    box = np.asarray(box, np.float64)
    m = int(round(margin * g))
    if g + 2 * m > (1 << (KEY_BITS // 2)) - 1:   # a sequence key holds a cell index in KEY_BITS bits
        from somv2v.errors import SomError
        raise SomError(f"sbr_wide: a {g} x {g} feature grid grows to {g + 2 * m} cells a side, over the launch's "
                       f"{(1 << (KEY_BITS // 2)) - 1}")
    cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
    return np.array([box[0] - m * cw, box[1] - m * ch, box[2] + m * cw, box[3] + m * ch]), m


def _wide_sums(pts, bw, g, n, sx, sy, sxx, syy, sxy, top, bottom):
    """One pass over a whole cloud ``pts`` [M, 3] for the ``sbr_wide`` launch grid ``bw``: each point rounded
    to float32 (as the point store keeps them), kept when inside ``bw``, then ``specular._surface_sums``'
    count and sums and ``_heights``' top and bottom, by their rules and in point order, so the floats are
    those of the gathered points (issue 13: one pass instead of a mask, a gather, a cast and two passes)."""
    kx = g / (bw[2] - bw[0])
    ky = g / (bw[3] - bw[1])
    for i in range(pts.shape[0]):
        x = np.float64(np.float32(pts[i, 0]))
        y = np.float64(np.float32(pts[i, 1]))
        if not (x >= bw[0] and x <= bw[2] and y >= bw[1] and y <= bw[3]):
            continue
        z = np.float64(np.float32(pts[i, 2]))
        ux = (x - bw[0]) * kx
        uy = (y - bw[1]) * ky
        if ux >= 0 and ux <= g and uy >= 0 and uy <= g:
            c = min(int(ux), g - 1) * g + min(int(uy), g - 1)
            n[c] += 1.0
            sx[c] += x
            sy[c] += y
            sxx[c] += x * x
            syy[c] += y * y
            sxy[c] += x * y
            if z > top[c]:
                top[c] = z
            if z < bottom[c]:
                bottom[c] = z


def sbr_wide_layers(around, box, tx, rx, g: int, names=("sbr_wide",)) -> dict:
    """The wide layers of ``names`` ({name: [g, g] float64}), each from a launch over the link's two whole
    (height-filtered) clouds in ``wide_box``, cropped to the box: ``sbr_wide`` is its ``sbr_image``,
    ``sbr_wide_rays`` its ``sbr`` (the miss-distance score the launch makes on the way, at no extra cost),
    ``sbr_wide_fast`` the ``sbr_image`` of a launch with half the rays over half the margin,
    ``sbr_wide_halfrays`` that of a launch with half the rays over the whole margin,
    ``sbr_wide_coarse`` (``_fast``: half the rays) that of a launch over the whole margin on cells of
    2 x 2 feature cells, each launch cell's score repeated over its feature cells. Layers of
    the same launch settings (``WIDE_LAYERS``) share one launch.

    Why: the features keep only the points inside the VR ellipse, and the label keeps the scatterers
    inside it, but a path with one vertex inside may have its others outside. On 200 held-out validation
    links (high VTD) 14 % of the label's non-zero cells held only such paths, and those were 39 % of the
    cells ``sbr_image`` scores 0: the VR's launch cannot find a path whose other wall it has no points of.
    ``around``: the two clouds ([M, 3] each, world frame; rounded to float32 here, as the point store
    keeps them, so the live and the offline layers are equal). The points are read in place by one
    compiled pass per cloud (``_wide_sums``): equal, bit for bit, to ``sbr_wide_layer_gathered``."""
    box = np.asarray(box, np.float32).astype(np.float64)
    if not AVAILABLE:
        warm_up()
    tx, rx = (np.asarray(q, np.float32).astype(np.float64) for q in (tx, rx))
    out = {}
    launch_of = {x: WIDE_LAYERS[x][:2] + WIDE_LAYERS[x][3:] for x in names}   # (margin, rays, cells per launch cell)
    for key in dict.fromkeys(launch_of.values()):
        margin, n_rays, k = key
        mine = [x for x in names if launch_of[x] == key]
        if g % k:
            from somv2v.errors import SomError
            raise SomError(f"{mine[0]}: a {g} x {g} feature grid does not split into launch cells of {k} x {k}")
        gk = g // k
        bw, m = wide_box(box, gk, margin)
        big = gk + 2 * m
        sums = np.zeros((6, big * big))
        top, bottom = np.full(big * big, -np.inf), np.full(big * big, np.inf)
        for c in around:
            c = np.asarray(c)
            if c.dtype not in (np.float32, np.float64):
                c = c.astype(np.float64)
            _wide_sums(np.ascontiguousarray(c.reshape(-1, 3)), bw, big, *sums, top, bottom)
        got = _layers(surface_cells(*sums), top, bottom, bw, tx, rx, big, tuple(WIDE_LAYERS[x][2] for x in mine),
                      n_rays)
        for x in mine:
            crop = got[WIDE_LAYERS[x][2]][m:m + gk, m:m + gk]
            out[x] = crop if k == 1 else np.ascontiguousarray(np.repeat(np.repeat(crop, k, 0), k, 1))
    return {x: out[x] for x in names}


def sbr_wide_layer(around, box, tx, rx, g: int) -> np.ndarray:
    """The ``sbr_wide`` layer [g, g] float64 alone (``sbr_wide_layers``)."""
    return sbr_wide_layers(around, box, tx, rx, g)["sbr_wide"]


def sbr_wide_layer_gathered(around, box, tx, rx, g: int) -> np.ndarray:
    """``sbr_wide_layer`` by the path before ``_wide_sums`` (mask, gather, cast, ``sbr_layers``): the
    reference its test compares with, and the benchmark's "before"."""
    box = np.asarray(box, np.float32).astype(np.float64)
    bw, m = wide_box(box, g)
    tx, rx = (np.asarray(q, np.float32).astype(np.float64) for q in (tx, rx))
    img = sbr_layers(gathered_wide_points(around, bw), bw, tx, rx, g + 2 * m, ("sbr_image",))["sbr_image"]
    return img[m:m + g, m:m + g]


def gathered_wide_points(around, bw) -> np.ndarray:
    """The points of the clouds ``around`` inside the wide box ``bw``, as float32 [M, 3], cloud after cloud
    (the gathered path's input)."""
    pts = []
    for c in around:
        c = np.asarray(c, np.float32).reshape(-1, 3)
        pts.append(c[(c[:, 0] >= bw[0]) & (c[:, 0] <= bw[2]) & (c[:, 1] >= bw[1]) & (c[:, 1] <= bw[3])])
    return np.concatenate(pts) if pts else np.zeros((0, 3), np.float32)


def sbr_layer(points, box, tx, rx, g: int) -> np.ndarray:
    """The ``sbr`` layer [g, g] float64 alone (``sbr_layers``)."""
    return sbr_layers(points, box, tx, rx, g, ("sbr",))["sbr"]


def warm_up(background: bool = False, after=None) -> bool:
    """Compile (or load from numba's cache) the launch loop; False without numba (``somv2v.jit``)."""
    from somv2v.jit import compile_once
    return compile_once(_LOCK, lambda: AVAILABLE, _build, "sbr-kernel-warm-up", background, after)


def _build(jit) -> None:
    global AVAILABLE, _launch, _heights, _refine, _sbr_grid, _wide_sums, _reflectors
    k, mh, ws = jit(_launch), jit(_heights), jit(_wide_sums)
    z = np.zeros((4, 4))
    box = np.array([0.0, 0.0, 4.0, 4.0])
    keys = np.zeros(8, np.int64)
    zb = np.zeros((4, 4), np.bool_)
    for full in (False, True):
        k(zb, z, z, z, z, box, 0.5, 0.5, 3.5, 3.5, 8, 3, 2.5, 3.0, np.full((3, 4, 4), np.inf), 3.0, False,
          keys, np.zeros(1, np.int64), full)
    rfl = jit(_reflectors)
    rfl(z, z, 1.0, z, 3.0)
    for to32 in (False, True):
        mh(np.array([1.0]), np.array([1.0]), np.array([1.0]), np.ones(1, np.bool_), to32, box, 4, np.full(16, -np.inf),
           np.full(16, np.inf))
    for dt in (np.float32, np.float64):  # the point store's float32 clouds and the live node's float64 ones
        ws(np.ones((1, 3), dt), box, 4, *np.zeros((6, 16)), np.full(16, -np.inf), np.full(16, np.inf))
    _wide_sums = ws
    rf = jit(_refine)
    for need in (np.zeros((0, 0), np.bool_), zb):
        rf(zb, z, z, z, box, 0.5, 0.5, 3.5, 3.5, keys[:0], 0.17, 0.5, 3.0, need, np.zeros((4, 4)))
    _launch, _heights, _refine, _reflectors = k, mh, rf, rfl  # before jit(_sbr_grid): it binds the compiled ones
    sg = jit(_sbr_grid)
    for img, need in ((np.zeros((0, 0)), np.zeros((0, 0), np.bool_)), (np.zeros((4, 4)), np.zeros((0, 0), np.bool_)),
                      (np.zeros((4, 4)), zb)):
        sg(z, z, 1.0, z, z, z, box, 0.5, 0.5, 3.5, 3.5, 8, 3, 3.0, 2.5, 3.0, 1.0, np.zeros((4, 4)), 10.0, 0.17, 0.5, 3.0,
           need, img)
    _sbr_grid = sg
    AVAILABLE = True
