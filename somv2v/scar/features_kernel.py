"""The scar node's feature kernel: VR test, bounding box, density counts and maximum height of one
link in two fused passes over its two prepared clouds, compiled by numba with the GIL released.

Why: the numpy path makes ~20 passes over each link's ~34k points and holds the GIL between them,
so two feature threads hardly overlap (issue 13). Here one pass decides the VR and the box, a second
bins the kept points; ``nogil=True`` lets the node's feature threads run on both cores at once.

The arithmetic is the numpy path's, operation for operation and in float64 (no fastmath, so no
FMA contraction or reassociation), so the maps are bit-identical to ``extract_features``
(tests/test_scar_fast_features.py compares them on real frames). The per-cell layers (position
encoding, extra layers) stay in numpy: they touch 6400 cells, not tens of thousands of points.
"""
from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # the numpy path (features.link_features) is used instead
    numba = None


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


if numba is not None:
    # cache=True: the compiled code is kept beside the module (or in NUMBA_CACHE_DIR), so a respawned
    # node does not pay the compile again
    _vr_box = numba.njit(nogil=True, cache=True)(_vr_box)
    _bin = numba.njit(nogil=True, cache=True)(_bin)

AVAILABLE = numba is not None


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


def warm_up() -> None:
    """Compile (or load from numba's cache) both passes before data arrives (see map_kernels.warm_up)."""
    if not AVAILABLE:
        return
    from somv2v.scar.features import FeatureConfig, VehicleCloud
    c = VehicleCloud(np.array([[1.0, 2.0, 1.0], [3.0, 4.0, 2.0]]), FeatureConfig())
    tx, rx = np.array([0.0, 0.0, 1.5]), np.array([5.0, 5.0, 1.5])
    mask, *_ = vr_box(c, tx, rx, 30.0)
    bin_points(((c, mask),), np.array([0.0, 0.0, 5.0, 5.0]), 80)
