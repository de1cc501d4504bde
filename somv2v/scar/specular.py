"""Specular geometry of a link on its LiDAR surfaces: the ``specular`` and ``specular2`` layers.

Why (issue 10): the label's scatterers are the vertices of specular paths, exact image-method
solutions of the scene's geometry. A network that must rediscover that geometry from point
densities learns which facades light up in its training worlds instead. These layers hand it
the geometry, computed from the LiDAR alone, so they mean the same thing in every world:

- ``specular``: first order. Each feature cell's LiDAR surface (the principal axis of its
  points in x-y, as the ``mirror`` layer) is scored by how well its normal matches the bisector
  of the directions to Tx and Rx: exp(-(r / SPECULAR_WIDTH)^2) with r = |sin| of their angle.
- ``specular2``: second order, Tx -> p1 -> p2 -> Rx. From each surface cell p1 the ray from Tx
  is reflected about p1's normal and marched over the grid to the first surface cells it meets
  (at most ``SECOND_ORDER_HITS``); at each such p2 the mirror condition between p1 and Rx is
  scored as above, and both p1 and p2 keep their best score. Both directions (from Tx and
  from Rx) are marched, so A->B and B->A get the same layer (the label is reciprocal).

Both are 0 on cells with fewer than 3 points (no surface), so max-pooling keeps "a good
mirror somewhere in this block" (the ``mirror`` layer's residual is 1 there, which max-pooling
would spread instead). All in 2-D: a ground bounce does not move a path's horizontal
projection, and most of the label's vertices sit on vertical facades and vehicle sides.

Measured before adding them (held-out validation scenes, high VTD; /work notes of issue 10):
the share of label-positive cells with a first-order vertex is 23 %; a gradient-boosted
classifier on per-cell counts of such scores reached AUC 0.95 where every SegNet row sat at 0.86.

The second-order march and the per-cell point sums are loops, compiled by numba (nogil) once
``warm_up()`` has them; until then, and without numba, the march runs as Python and the sums as
``np.bincount`` (the same numbers, slower).

``link_layers`` (issue 13) computes a link's ``FUSED_LAYERS`` (these two, and every other extra
layer of features.py) in ONE compiled, GIL-free call, straight from the two
clouds' columns and VR masks: sums, surface statistics, first-order score, second-order march and
score, antennas bump and excess path. The live node's two feature threads then overlap, and no
valid points are gathered. ``features.fill_extra_layers`` uses it once ready, offline too, and
otherwise ``features.numpy_extra_layers`` (the functions below, by numpy): the same numbers up to
the last bit of numpy's SIMD exp / atan2 / cos / sin (tests/test_scar_fused_layers.py).
"""
from __future__ import annotations

import math
import threading

import numpy as np

from somv2v.scar.grid_skip import chessboard_distance as _chessboard

SPECULAR_WIDTH = 0.15  # |sin| at which the score falls to 1/e (~8.6 deg)
SECOND_ORDER_HITS = 2  # surface cells a reflected ray may meet before it stops (walls are thick)
MIN_POINTS = 3          # a cell needs this many points for a surface direction

AVAILABLE = False
_LOCK = threading.Lock()
_BACKGROUND = False  # a node compiles in the background and uses Python meanwhile
_NO_NUMBA = False  # fused_ready found no numba: it does not try again


def _surface_sums(xs, ys, mask, to32, box, g, n, sx, sy, sxx, syy, sxy):
    """One pass over the points where ``mask``: per-cell count and sums of x, y, x^2, y^2, xy (in point
    order, as ``np.bincount`` adds them, so the sums are the same floats); ``cell_index``'s rule.
    to32: each coordinate through float32 first (the live node's float64 columns)."""
    kx = g / (box[2] - box[0])
    ky = g / (box[3] - box[1])
    for i in range(xs.shape[0]):
        if not mask[i]:
            continue
        x, y = xs[i], ys[i]
        if to32:
            x, y = np.float64(np.float32(x)), np.float64(np.float32(y))
        ux = (x - box[0]) * kx
        uy = (y - box[1]) * ky
        if ux >= 0 and ux <= g and uy >= 0 and uy <= g:
            ix = min(int(ux), g - 1)
            iy = min(int(uy), g - 1)
            c = ix * g + iy
            n[c] += 1.0
            sx[c] += x
            sy[c] += y
            sxx[c] += x * x
            syy[c] += y * y
            sxy[c] += x * y


def surface_stats(points, box, g: int):
    """Per-cell point count, mean x, mean y and surface direction (rad) [g*g] of ``points``."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    box = np.asarray(box, np.float64)
    if AVAILABLE:
        n, sx, sy, sxx, syy, sxy = (np.zeros(g * g) for _ in range(6))
        _surface_sums(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), np.ones(len(pts), np.bool_),
                      False, box, g, n, sx, sy, sxx, syy, sxy)
    else:
        from somv2v.scar.features import cell_index
        ix, iy, inside = cell_index(pts[:, :2], box, g)
        flat = (ix * g + iy)[inside]
        x, y = pts[inside, 0], pts[inside, 1]
        bc = lambda w=None: np.bincount(flat, weights=w, minlength=g * g)  # noqa: E731
        n, sx, sy, sxx, syy, sxy = bc(), bc(x), bc(y), bc(x * x), bc(y * y), bc(x * y)
    return stats_from_sums(n, sx, sy, sxx, syy, sxy)


def stats_from_sums(n, sx, sy, sxx, syy, sxy):
    """``surface_stats`` from the per-cell count and sums (``_surface_sums``): count, mean x, mean y,
    surface direction (rad); NaN where a cell has no points."""
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my = sx / n, sy / n
        cxx, cyy, cxy = sxx / n - mx**2, syy / n - my**2, sxy / n - mx * my
    theta = 0.5 * np.arctan2(2 * cxy, cxx - cyy)  # direction of the surface in x-y
    return n, mx, my, theta


def first_order_residual(n, theta, box, tx, rx, g: int) -> np.ndarray:
    """|sin| of the angle between each cell's normal and the Tx/Rx bisector [g, g]; 1 where < 3 points.

    Computed on the surface cells only (a few hundred of 6400); element by element, so each
    value is what the whole-grid computation gives."""
    n = np.asarray(n).reshape(-1)
    cells = np.flatnonzero(n >= MIN_POINTS)
    cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
    px = (box[0] + (np.arange(g) + 0.5) * cw)[cells // g]  # as features._cell_centres
    py = (box[1] + (np.arange(g) + 0.5) * ch)[cells % g]
    th = np.asarray(theta).reshape(-1)[cells]
    ut = np.stack([tx[0] - px, tx[1] - py])
    ur = np.stack([rx[0] - px, rx[1] - py])
    b = ut / np.maximum(np.hypot(*ut), 1e-9) + ur / np.maximum(np.hypot(*ur), 1e-9)
    b /= np.maximum(np.hypot(*b), 1e-9)
    # the normal is perpendicular to the surface direction: |sin(normal, b)| = |cos(surface, b)|
    out = np.ones(g * g)
    out[cells] = np.nan_to_num(np.abs(np.cos(th) * b[0] + np.sin(th) * b[1]), nan=1.0)
    return out.reshape(g, g)


def _second_order(n, mx, my, theta, box, tx0, tx1, rx0, rx1, max_hits, min_points, out, skip):
    """Best second-order mirror residual of every cell into ``out`` [g, g] (initialised to 1).
    skip [g, g]: each cell's chessboard distance to the nearest surface cell (``grid_skip``; all 0: the
    plain march, which tests every step)."""
    g = n.shape[0]
    cw = (box[2] - box[0]) / g
    ch = (box[3] - box[1]) / g
    h = 0.5 * min(cw, ch)  # march step: half a cell, so no cell on the ray is skipped
    for a in range(g):
        for b in range(g):
            if n[a, b] < min_points:
                continue
            px, py = mx[a, b], my[a, b]
            nx, ny = -np.sin(theta[a, b]), np.cos(theta[a, b])  # normal of p1's surface
            for src in range(2):  # Tx -> p1 -> p2 -> Rx, and Rx -> p1 -> p2 -> Tx
                if src == 0:
                    ax, ay, bx, by = tx0, tx1, rx0, rx1
                else:
                    ax, ay, bx, by = rx0, rx1, tx0, tx1
                dx, dy = px - ax, py - ay
                dn = np.sqrt(dx * dx + dy * dy)
                if dn < 1e-9:
                    continue
                dx, dy = dx / dn, dy / dn
                k = dx * nx + dy * ny
                ox, oy = dx - 2.0 * k * nx, dy - 2.0 * k * ny  # reflected direction
                hits = 0
                la, lb = a, b
                s = 0
                while s < 4 * g - 1:
                    s += 1
                    ia = int(np.floor((px + s * h * ox - box[0]) / cw))
                    ib = int(np.floor((py + s * h * oy - box[1]) / ch))
                    if ia < 0 or ib < 0 or ia >= g or ib >= g:
                        break
                    if ia == la and ib == lb:
                        continue
                    la, lb = ia, ib
                    if skip[ia, ib] >= 2:
                        # a half-cell step moves the cell by at most one in each axis (one more for
                        # rounding): the next 2 D - 3 steps meet no surface cell, so they are not taken
                        # (the position is computed from s, not accumulated: the same floats after)
                        s += 2 * skip[ia, ib] - 3
                        continue
                    if abs(ia - a) <= 1 and abs(ib - b) <= 1:
                        continue  # p1's own surface
                    if n[ia, ib] < min_points:
                        continue
                    hits += 1
                    qx, qy = mx[ia, ib], my[ia, ib]
                    ux, uy = px - qx, py - qy
                    un = np.sqrt(ux * ux + uy * uy)
                    vx, vy = bx - qx, by - qy
                    vn = np.sqrt(vx * vx + vy * vy)
                    if un > 1e-9 and vn > 1e-9:
                        cx, cy = ux / un + vx / vn, uy / un + vy / vn
                        cn = np.sqrt(cx * cx + cy * cy)
                        if cn > 1e-9:
                            r = abs(np.cos(theta[ia, ib]) * cx / cn + np.sin(theta[ia, ib]) * cy / cn)
                            if r < out[a, b]:
                                out[a, b] = r
                            if r < out[ia, ib]:
                                out[ia, ib] = r
                    if hits >= max_hits:
                        break


def second_order_residual(n, mx, my, theta, box, tx, rx, g: int) -> np.ndarray:
    """Best |sin| residual of a second-order specular path through each cell [g, g]; 1 where none."""
    if not AVAILABLE and not _BACKGROUND:
        warm_up()  # training and evaluation: compile (or load) once, before the first march
    out = np.ones((g, g))
    nn = np.ascontiguousarray(np.asarray(n, np.float64).reshape(g, g))
    f = lambda a: np.ascontiguousarray(np.nan_to_num(np.asarray(a, np.float64)).reshape(g, g))  # noqa: E731
    _second_order(nn, f(mx), f(my), f(theta), np.asarray(box, np.float64), float(tx[0]), float(tx[1]),
                  float(rx[0]), float(rx[1]), SECOND_ORDER_HITS, float(MIN_POINTS), out,
                  _chessboard(nn >= MIN_POINTS))
    return out


def score(residual: np.ndarray, n, g: int) -> np.ndarray:
    """exp(-(r / SPECULAR_WIDTH)^2) on cells with a surface, 0 elsewhere [g, g]."""
    s = np.exp(-((np.asarray(residual, np.float64) / SPECULAR_WIDTH) ** 2))
    return np.where(np.asarray(n).reshape(g, g) >= MIN_POINTS, s, 0.0)


def specular_layers(points, box, tx, rx, g: int, which) -> dict:
    """{name: [g, g] float64} for ``which`` among ``specular``, ``specular2`` (one surface pass)."""
    n, mx, my, theta = surface_stats(points, box, g)
    out = {}
    if "specular" in which:
        out["specular"] = score(first_order_residual(n, theta, box, tx, rx, g), n, g)
    if "specular2" in which:
        out["specular2"] = score(second_order_residual(n, mx, my, theta, box, tx, rx, g), n, g)
    return out


# what link_layers computes in its one compiled pass (the order of its slots): every extra layer
FUSED_LAYERS = ("specular", "specular2", "antennas", "excess", "mirror", "occupancy", "cell_size")


def _link_layers(xa, ya, ma, xb, yb, mb, occupied, box, tx0, tx1, rx0, rx1, s2, max_hits, slots, out, sums, want_sums):
    """The FUSED_LAYERS of one link into ``out[slots[k]]`` (float32 [C, g, g]; slot -1: not asked for;
    cell_size fills slots[6] and the channel after it). occupied: bool [g, g], density > 0.
    sums: zeros [6, g*g], filled with the per-cell count and sums of ``_surface_sums`` whenever a
    layer needs the surfaces or ``want_sums`` (the ray layers take them from here: one pass, no
    gathered points).

    The valid points are the masked points of cloud a (Tx's), then of cloud b (Rx's), each coordinate
    cast to float32 first: the float32 points that features.extra_layers gets, in the same order, so
    the per-cell sums are the floats np.bincount gives. Then, element by element, the formulas of
    surface_stats, first_order_residual, _second_order, score and extra_layers' other layers.
    exp / atan2 / cos / sin are libm's (math.*, also in the Python twin); numpy's SIMD loops can
    differ from them in the last bit, which float32 rounding almost always hides."""
    g = out.shape[1]
    n, sx, sy, sxx, syy, sxy = sums[0], sums[1], sums[2], sums[3], sums[4], sums[5]
    s_first, s_second, s_ant, s_exc, s_mirror, s_occ, s_cell = slots[0], slots[1], slots[2], slots[3], slots[4], \
        slots[5], slots[6]
    surfaces = s_first >= 0 or s_second >= 0 or s_mirror >= 0 or want_sums
    if surfaces:
        _surface_sums(xa, ya, ma, True, box, g, n, sx, sy, sxx, syy, sxy)
        _surface_sums(xb, yb, mb, True, box, g, n, sx, sy, sxx, syy, sxy)
    cw = (box[2] - box[0]) / g
    ch = (box[3] - box[1]) / g
    d = np.hypot(rx0 - tx0, rx1 - tx1)
    nn = n.reshape((g, g))
    mx, my, th = np.zeros((g, g)), np.zeros((g, g)), np.zeros((g, g))
    for i in range(g):
        px = box[0] + (i + 0.5) * cw
        for j in range(g):
            py = box[1] + (j + 0.5) * ch
            k = i * g + j
            if surfaces:
                if n[k] >= MIN_POINTS:
                    # surface_stats
                    mxk, myk = sx[k] / n[k], sy[k] / n[k]
                    cxx = sxx[k] / n[k] - mxk * mxk
                    cyy = syy[k] / n[k] - myk * myk
                    cxy = sxy[k] / n[k] - mxk * myk
                    t = 0.5 * math.atan2(2 * cxy, cxx - cyy)
                    mx[i, j], my[i, j], th[i, j] = mxk, myk, t
                    # first_order_residual
                    ut0, ut1, ur0, ur1 = tx0 - px, tx1 - py, rx0 - px, rx1 - py
                    ht = max(np.hypot(ut0, ut1), 1e-9)
                    hr = max(np.hypot(ur0, ur1), 1e-9)
                    b0 = ut0 / ht + ur0 / hr
                    b1 = ut1 / ht + ur1 / hr
                    hb = max(np.hypot(b0, b1), 1e-9)
                    r = abs(math.cos(t) * (b0 / hb) + math.sin(t) * (b1 / hb))
                    if r != r:
                        r = 1.0
                    if s_mirror >= 0:
                        out[s_mirror, i, j] = r
                    if s_first >= 0:
                        q = r / SPECULAR_WIDTH
                        out[s_first, i, j] = math.exp(-(q * q))
                else:
                    if s_mirror >= 0:
                        out[s_mirror, i, j] = 1.0
                    if s_first >= 0:
                        out[s_first, i, j] = 0.0
            if s_ant >= 0:
                a, b = (px - tx0) / cw, (py - tx1) / ch
                et = (a * a + b * b) / s2
                a, b = (px - rx0) / cw, (py - rx1) / ch
                er = (a * a + b * b) / s2
                # exp(-e) < 2^-150 for e > 104 rounds to float32 0 whatever it is: skip it (most cells far from both)
                bump = 0.0
                if et <= 104.0:
                    bump = math.exp(-et)
                if er <= 104.0:
                    bump = max(bump, math.exp(-er))
                out[s_ant, i, j] = bump
            if s_exc >= 0:
                out[s_exc, i, j] = np.hypot(px - tx0, py - tx1) + np.hypot(px - rx0, py - rx1) - d
            if s_occ >= 0:
                out[s_occ, i, j] = 1.0 if occupied[i, j] else 0.0
            if s_cell >= 0:
                out[s_cell, i, j] = cw
                out[s_cell + 1, i, j] = ch
    if s_second >= 0:
        res = np.ones((g, g))
        _second_order(nn, mx, my, th, box, tx0, tx1, rx0, rx1, max_hits, float(MIN_POINTS), res,
                      _chessboard(nn >= MIN_POINTS))
        for i in range(g):
            for j in range(g):
                q = res[i, j] / SPECULAR_WIDTH
                out[s_second, i, j] = math.exp(-(q * q)) if nn[i, j] >= MIN_POINTS else 0.0


_NO_POINTS = (np.zeros(0), np.zeros(0), np.zeros(0, np.bool_))


def link_layers(clouds, box, tx, rx, channels: dict, out, density=None, sums=None) -> None:
    """Layers among FUSED_LAYERS of one link into ``out[channels[name]]`` (float32 [C, g, g]), in one
    compiled, GIL-free pass (the Python twin where numba is not ready: slow, for tests). ``sums``:
    zeros [6, g*g] to receive the surface sums (``stats_from_sums`` turns them into surface_stats).

    clouds: one or two (x, y, mask[, z]) float64 columns and bool masks; the link's valid points are
    the masked points, cloud after cloud (Tx's, then Rx's: the order of the concatenated points).
    box, tx, rx go through float32 first, as extra_layers does. density: the link's density map
    (for occupancy)."""
    from somv2v.scar.features import ANTENNA_SIGMA_CELLS
    clouds = tuple(clouds) + (_NO_POINTS,) * (2 - len(clouds))
    (xa, ya, ma), (xb, yb, mb) = (c[:3] for c in clouds)  # a cloud's z (4th) is for raylaunch only
    box = np.asarray(box, np.float32).astype(np.float64)
    tx = np.asarray(tx, np.float32).astype(np.float64)
    rx = np.asarray(rx, np.float32).astype(np.float64)
    slots = np.array([channels.get(x, -1) for x in FUSED_LAYERS], np.int64)
    g = out.shape[-1]
    occupied = (np.ascontiguousarray(np.asarray(density).reshape(g, g) > 0) if "occupancy" in channels
                else np.zeros((g, g), np.bool_))
    want = sums is not None
    _link_layers(xa, ya, ma, xb, yb, mb, occupied, box, float(tx[0]), float(tx[1]), float(rx[0]), float(rx[1]),
                 2.0 * ANTENNA_SIGMA_CELLS**2, SECOND_ORDER_HITS, slots, out, sums if want else np.zeros((6, g * g)),
                 want)


def fused_ready() -> bool:
    """True when link_layers runs compiled. Outside a node (training, evaluation, tests) it compiles
    (or loads) first, once, so that every sample of a run takes the same path."""
    global _NO_NUMBA
    if not AVAILABLE and not _BACKGROUND and not _NO_NUMBA:
        # a second thread that comes here meanwhile waits for the first one's build (compile_once's lock)
        _NO_NUMBA = not warm_up()
    return AVAILABLE


def warm_up(background: bool = False, after=None) -> bool:
    """Compile (or load from numba's cache) the second-order march; False without numba.
    background: in a daemon thread (the Python march meanwhile), as the scar node does; after: what
    that thread runs first (``somv2v.jit.compile_once``)."""
    global _BACKGROUND
    from somv2v.jit import compile_once
    _BACKGROUND = _BACKGROUND or background
    return compile_once(_LOCK, lambda: AVAILABLE, _build, "specular-kernel-warm-up", background, after)


def _build(jit) -> None:
    global AVAILABLE, _second_order, _surface_sums, _link_layers, _chessboard
    k, ss, ll, cb = jit(_second_order), jit(_surface_sums), jit(_link_layers), jit(_chessboard)
    z = np.zeros((4, 4))
    box = np.array([0.0, 0.0, 4.0, 4.0])
    k(z, z, z, z, box, 0.5, 0.5, 3.5, 3.5, 2, 3.0, np.ones((4, 4)), cb(z >= 3.0))
    a = [np.zeros(16) for _ in range(6)]
    ss(np.array([1.0, 2.0]), np.array([1.0, 3.0]), np.ones(2, np.bool_), False, box, 4, *a)
    # before link_layers compiles: numba binds the compiled helpers into the kernels that call them
    _second_order, _surface_sums, _chessboard = k, ss, cb
    xs, m = np.array([1.0, 3.0]), np.ones(2, np.bool_)
    ll(xs, xs, m, xs, xs, m, np.zeros((4, 4), np.bool_), box, 0.5, 0.5, 3.5, 3.5, 4.5, 2, np.arange(7, dtype=np.int64),
       np.zeros((8, 4, 4), np.float32), np.zeros((6, 16)), False)
    _link_layers = ll
    AVAILABLE = True
