"""The scar node's feature kernel: VR test, bounding box, density counts and maximum height of one
link in two fused passes over its two prepared clouds, compiled by numba with the GIL released.

Why: the numpy path makes ~20 passes over each link's ~34k points and holds the GIL between them,
so two feature threads hardly overlap (issue 13). Here one pass decides the VR and the box, a second
bins the kept points; ``nogil=True`` lets the node's feature threads run on both cores at once.

The arithmetic is the numpy path's, operation for operation and in float64 (no fastmath, so no
FMA contraction or reassociation), so the maps are bit-identical to ``extract_features``
(tests/test_scar_fast_features.py compares them on real frames). The per-cell layers (position
encoding, extra layers) stay in numpy: they touch 6400 cells, not tens of thousands of points.

As in somv2v/channel/map_kernels.py, the kernels are used once ``warm_up()`` has them ready;
until then, and without numba, ``features.link_features`` takes the numpy path.
"""
from __future__ import annotations

import threading

import numpy as np

AVAILABLE = False
_LOCK = threading.Lock()


def _vr_box(xs, ys, zs, tx0, tx1, tx2, rx0, rx1, rx2, major, mask):
    """Pass 1 over one cloud: mask of the points in the VR ellipsoid; (n, xmin, ymin, xmax, ymax) of them."""
    n = 0
    xmin = np.inf
    ymin = np.inf
    xmax = -np.inf
    ymax = -np.inf
    for i in range(xs.shape[0]):
        x, y, z = xs[i], ys[i], zs[i]
        st = np.sqrt((x - tx0) ** 2 + (y - tx1) ** 2 + (z - tx2) ** 2)
        sr = np.sqrt((x - rx0) ** 2 + (y - rx1) ** 2 + (z - rx2) ** 2)
        inside = st + sr <= major
        mask[i] = inside
        if inside:
            n += 1
            if x < xmin:
                xmin = x
            if x > xmax:
                xmax = x
            if y < ymin:
                ymin = y
            if y > ymax:
                ymax = y
    return n, xmin, ymin, xmax, ymax


def _bin(xs, ys, zs, mask, box, g, counts, height):
    """Pass 2 over one cloud: count the kept points per cell and keep each cell's maximum height."""
    sx = g / (box[2] - box[0])
    sy = g / (box[3] - box[1])
    for i in range(xs.shape[0]):
        if not mask[i]:
            continue
        ux = (xs[i] - box[0]) * sx
        uy = (ys[i] - box[1]) * sy
        ix = int(ux)  # truncation == floor: every kept point lies inside its own bounding box
        iy = int(uy)
        if ix > g - 1:
            ix = g - 1
        if iy > g - 1:
            iy = g - 1
        if ix < 0:
            ix = 0
        if iy < 0:
            iy = 0
        k = ix * g + iy
        counts[k] += 1
        if zs[i] > height[k]:
            height[k] = zs[i]



def vr_box(cloud, tx, rx, major):
    mask = np.empty(cloud.x.shape[0], np.bool_)
    # scalars, not the pose arrays: a decoded message's arrays are read-only, another numba signature
    n, x0, y0, x1, y1 = _vr_box(cloud.x, cloud.y, cloud.z, float(tx[0]), float(tx[1]), float(tx[2]),
                                float(rx[0]), float(rx[1]), float(rx[2]), float(major), mask)
    return mask, n, x0, y0, x1, y1


def bin_points(clouds_masks, box, g):
    """counts (int64 [g*g]) and maximum height (float64 [g*g], 0 where empty) of the kept points."""
    counts = np.zeros(g * g, np.int64)
    height = np.zeros(g * g)
    for cloud, mask in clouds_masks:
        _bin(cloud.x, cloud.y, cloud.z, mask, box, g, counts, height)
    return counts, height


def _prepare(pts, r00, r01, r02, r10, r11, r12, r20, r21, r22, t0, t1, t2, h_lo, h_hi, xs, ys, zs):
    """One vehicle's scan (float32 [N, 3], sensor frame) to world-frame columns, keeping the points
    with H_g <= z <= H_h: sensor_to_world's arithmetic, then height_filter's test. Returns the count."""
    k = 0
    for i in range(pts.shape[0]):
        x = np.float64(pts[i, 0])
        y = np.float64(pts[i, 1])
        z = np.float64(pts[i, 2])
        zw = ((x * r20 + y * r21) + z * r22) + t2
        if not (zw >= h_lo and zw <= h_hi):
            continue
        xs[k] = ((x * r00 + y * r01) + z * r02) + t0
        ys[k] = ((x * r10 + y * r11) + z * r12) + t1
        zs[k] = zw
        k += 1
    return k


def prepare(points, pose, h_lo, h_hi):
    """(x, y, z) float64 columns of a scan's height-filtered world-frame points."""
    from somv2v.world.lidar import yaw_rotation
    r = yaw_rotation(float(pose[3]))
    pts = np.asarray(points)
    n = pts.shape[0]
    xs, ys, zs = np.empty(n), np.empty(n), np.empty(n)
    k = _prepare(pts, r[0, 0], r[0, 1], r[0, 2], r[1, 0], r[1, 1], r[1, 2], r[2, 0], r[2, 1], r[2, 2],
                 float(pose[0]), float(pose[1]), float(pose[2]), float(h_lo), float(h_hi), xs, ys, zs)
    return xs[:k], ys[:k], zs[:k]


def _maps3(counts, height, box0, box1, cw, ch, tx0, tx1, rx0, rx1, g, out):
    """The paper's three maps into out (float32 [3, g, g]): density (counts / cell area), maximum
    height, position encoding (mean horizontal distance of the cell centre to Tx and Rx; empty cells
    take the maximum over the occupied ones, or over all cells when none is occupied); the numpy
    path's formulas (``features._link_maps``) in the same order."""
    area = cw * ch
    fill = -np.inf
    fill_all = -np.inf
    dist = np.empty(g * g)
    for i in range(g):
        x = box0 + (i + 0.5) * cw
        for j in range(g):
            y = box1 + (j + 0.5) * ch
            k = i * g + j
            d = 0.5 * (np.hypot(x - tx0, y - tx1) + np.hypot(x - rx0, y - rx1))
            dist[k] = d
            if d > fill_all:
                fill_all = d
            if counts[k] > 0 and d > fill:
                fill = d
    if fill == -np.inf:
        fill = fill_all
    for i in range(g):
        for j in range(g):
            k = i * g + j
            out[0, i, j] = counts[k] / area
            out[1, i, j] = height[k]
            out[2, i, j] = dist[k] if counts[k] > 0 else fill


def maps3(counts, height, box, tx, rx, g, out=None):
    """The paper's three maps (float32 [3, g, g], into ``out`` if given)."""
    out = np.empty((3, g, g), np.float32) if out is None else out
    cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
    _maps3(counts, height, float(box[0]), float(box[1]), float(cw), float(ch), float(tx[0]), float(tx[1]),
           float(rx[0]), float(rx[1]), int(g), out)
    return out


def warm_up(background: bool = False) -> bool:
    """Compile (or load from numba's cache) the passes, then switch link_features to them; False
    without numba. background: in a daemon thread (numpy meanwhile)."""
    from somv2v.jit import compile_once
    return compile_once(_LOCK, lambda: AVAILABLE, _build, "features-kernel-warm-up", background)


def _build(jit) -> None:
    global AVAILABLE, _vr_box, _bin, _maps3, _prepare
    vr, bn, m3, pr = jit(_vr_box), jit(_bin), jit(_maps3), jit(_prepare)
    xs = np.array([1.0, 3.0])
    mask = np.empty(2, np.bool_)
    vr(xs, xs, xs, 0.0, 0.0, 1.5, 5.0, 5.0, 1.5, 30.0, mask)
    bn(xs, xs, xs, mask, np.array([0.0, 0.0, 5.0, 5.0]), 80, np.zeros(6400, np.int64), np.zeros(6400))
    m3(np.zeros(6400, np.int64), np.zeros(6400), 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 5.0, 5.0, 80,
       np.empty((3, 80, 80), np.float32))
    o = np.empty(2)
    for writable in (True, False):   # a decoded scan's points are read-only: another signature
        p = np.zeros((2, 3), np.float32)
        p.setflags(write=writable)
        pr(p, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.8, 0.2, 8.0, o, o.copy(), o.copy())
    _vr_box, _bin, _maps3, _prepare = vr, bn, m3, pr
    AVAILABLE = True
