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


def warm_up(background: bool = False) -> bool:
    """Compile (or load from numba's cache) both passes, then switch link_features to them; False
    without numba. background: in a daemon thread (numpy meanwhile)."""
    if background:
        threading.Thread(target=warm_up, name="features-kernel-warm-up", daemon=True).start()
        return True
    global AVAILABLE, _vr_box, _bin
    with _LOCK:
        if AVAILABLE:
            return True
        try:
            import numba
        except ImportError:
            return False
        # cache=True: the compiled code is kept beside the module (or in NUMBA_CACHE_DIR), so a respawned
        # node loads it instead of compiling again
        jit = numba.njit(nogil=True, cache=True)
        vr, bn = jit(_vr_box), jit(_bin)
        xs = np.array([1.0, 3.0])
        mask = np.empty(2, np.bool_)
        vr(xs, xs, xs, 0.0, 0.0, 1.5, 5.0, 5.0, 1.5, 30.0, mask)
        bn(xs, xs, xs, mask, np.array([0.0, 0.0, 5.0, 5.0]), 80, np.zeros(6400, np.int64), np.zeros(6400))
        _vr_box, _bin = vr, bn
        AVAILABLE = True
        return True
