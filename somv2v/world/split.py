"""Train / validation / test split without leakage between neighbouring snapshots.

Consecutive snapshots are 100 ms apart and nearly identical, so a random per-sample split
would put near-copies of every test sample in the training set. Instead the timeline is
cut into blocks of ``block`` snapshots (50 = 5 s); blocks are dealt out 3 : 1 : 1 to
train / val / test by a seeded shuffle, and the ``guard`` snapshots at each edge where a
block meets a block of another split are dropped from both. All links of a snapshot go to
the same split (the two directions of a link see the same scatterers), and the same
assignment is used for every VTD: Car1-Car6 follow the same trajectories in all three
densities, so a snapshot of one VTD must not be tested while its twin of another is trained.
"""

from __future__ import annotations

import numpy as np

SPLITS = ("train", "val", "test")


def split_assignment(n_snapshots: int, block: int = 50, guard: int = 5, seed: int = 0,
                     ratios=(3, 1, 1)) -> np.ndarray:
    """Per snapshot (index 0 = snapshot 1): 0 train, 1 val, 2 test, -1 dropped (guard)."""
    n_blocks = -(-n_snapshots // block)
    total = sum(ratios)
    pattern = np.concatenate([np.full(r, k) for k, r in enumerate(ratios)])
    labels = np.resize(pattern, n_blocks)  # 3:1:1 in every run of 5 blocks
    # Make sure small builds still get all three splits.
    if n_blocks < total:
        labels = np.arange(n_blocks) % len(ratios)
    rng = np.random.default_rng(seed)
    labels = labels[rng.permutation(n_blocks)]
    per_snap = np.repeat(labels, block)[:n_snapshots].astype(np.int64)
    out = per_snap.copy()
    for i in range(1, n_snapshots):
        if per_snap[i] != per_snap[i - 1]:
            lo, hi = max(0, i - guard), min(n_snapshots, i + guard)
            out[lo:hi] = -1
    return out


def min_gap(assign: np.ndarray, a: int, b: int) -> int:
    """Smallest snapshot distance between a sample of split ``a`` and one of split ``b``."""
    ia, ib = np.flatnonzero(assign == a), np.flatnonzero(assign == b)
    if len(ia) == 0 or len(ib) == 0:
        return np.iinfo(np.int64).max
    pos = np.searchsorted(ib, ia)
    best = np.iinfo(np.int64).max
    for off in (-1, 0):
        j = np.clip(pos + off, 0, len(ib) - 1)
        best = min(best, int(np.abs(ib[j] - ia).min()))
    return best
