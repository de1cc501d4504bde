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
    diff = points[:, None, :] - points[None, :, :]
    nb = np.einsum("ijk,ijk->ij", diff, diff) <= eps * eps
    core = nb.sum(axis=1) >= min_samples
    labels = np.full(n, -1, np.int64)
    if not np.any(core):
        return labels
    ci = np.flatnonzero(core)
    adj = nb[np.ix_(ci, ci)]
    # connected components of the core graph by min-label propagation
    lab = np.arange(ci.size)
    big = ci.size
    while True:
        new = np.where(adj, lab[None, :], big).min(axis=1)
        if np.array_equal(new, lab):
            break
        lab = new
    _, comp = np.unique(lab, return_inverse=True)
    labels[ci] = comp
    # border points join the cluster of their first core neighbour
    border = np.flatnonzero(~core)
    if border.size:
        nbc = nb[np.ix_(border, ci)]
        has = nbc.any(axis=1)
        first = nbc.argmax(axis=1)
        labels[border[has]] = comp[first[has]]
    return labels
