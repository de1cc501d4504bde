"""DBSCAN for the few tens of scatterers of one link.

scikit-learn's ``DBSCAN`` gives the same partition (tests/test_channel_clusters.py checks it) but
costs ~1 ms per call in input validation alone; a link needs two calls per frame and the live node
runs 18 links at 10 Hz, so the live path uses this dense O(N^2) version (N is small).
"""
from __future__ import annotations

import numpy as np


def dbscan(points: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """Cluster labels 0..K-1, -1 for noise (scikit-learn semantics: a point counts itself)."""
    n = points.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    x = points[:, 0]
    y = points[:, 1]
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    d2 = dx * dx + dy * dy
    if points.shape[1] > 2:
        dz = points[:, 2][:, None] - points[:, 2][None, :]
        d2 += dz * dz
    nb = d2 <= eps * eps
    core = nb.sum(axis=1) >= min_samples
    labels = np.full(n, -1, np.int64)
    if not core.any():
        return labels
    ci = np.flatnonzero(core)
    adj = nb[np.ix_(ci, ci)].astype(np.float32)
    # connected components of the core graph: transitive closure by repeated squaring
    reach = adj
    for _ in range(int(np.ceil(np.log2(max(ci.size, 2)))) + 1):
        nxt = np.minimum(reach @ reach, 1.0)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    first = (reach > 0).argmax(axis=1)          # smallest core index reachable = component id
    _, comp = np.unique(first, return_inverse=True)
    labels[ci] = comp
    # border points join the cluster of their first core neighbour
    border = np.flatnonzero(~core)
    if border.size:
        nbc = nb[np.ix_(border, ci)]
        has = nbc.any(axis=1)
        f = nbc.argmax(axis=1)
        labels[border[has]] = comp[f[has]]
    return labels
