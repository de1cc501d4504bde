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
    if min_samples <= 2:
        # every point with a neighbour is core, so the clusters are the connected components of the
        # eps-graph and the noise points are the isolated ones (no border points exist)
        comp = _components(nb.astype(np.float32))
        iso = nb.sum(axis=1) < min_samples
        if iso.any():
            keep = ~iso
            labels = np.full(n, -1, np.int64)
            if keep.any():
                _, labels[keep] = np.unique(comp[keep], return_inverse=True)
            return labels
        return np.unique(comp, return_inverse=True)[1]
    core = nb.sum(axis=1) >= min_samples
    labels = np.full(n, -1, np.int64)
    if not core.any():
        return labels
    ci = np.flatnonzero(core)
    _, comp = np.unique(_components(nb[np.ix_(ci, ci)].astype(np.float32)), return_inverse=True)
    labels[ci] = comp
    # border points join the cluster of their first core neighbour
    border = np.flatnonzero(~core)
    if border.size:
        nbc = nb[np.ix_(border, ci)]
        has = nbc.any(axis=1)
        f = nbc.argmax(axis=1)
        labels[border[has]] = comp[f[has]]
    return labels


def _components(adj: np.ndarray) -> np.ndarray:
    """Component id (smallest reachable index) of each node of a symmetric 0/1 adjacency with
    self-loops: transitive closure by repeated squaring."""
    reach = adj
    for _ in range(int(np.ceil(np.log2(max(adj.shape[0], 2)))) + 1):
        nxt = np.minimum(reach @ reach, 1.0)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    return (reach > 0).argmax(axis=1)
