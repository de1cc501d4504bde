"""The 3:1:1 split has no leakage between neighbouring snapshots."""

import numpy as np

from somv2v.world.split import min_gap, split_assignment


def test_paper_size_split_ratios_and_gaps():
    a = split_assignment(1500, block=50, guard=5, seed=0)
    kept = a[a >= 0]
    frac = np.bincount(kept, minlength=3) / len(kept)
    assert np.allclose(frac, [0.6, 0.2, 0.2], atol=0.03)
    for x, y in ((0, 1), (0, 2), (1, 2)):
        assert min_gap(a, x, y) >= 2 * 5 + 1
    assert (a == -1).mean() < 0.15


def test_split_is_deterministic_and_seeded():
    assert np.array_equal(split_assignment(1500, seed=0), split_assignment(1500, seed=0))
    assert not np.array_equal(split_assignment(1500, seed=0), split_assignment(1500, seed=1))


def test_min_gap_detects_adjacent_samples():
    a = np.array([0, 0, 2, 2, 1])
    assert min_gap(a, 0, 2) == 1 and min_gap(a, 0, 1) == 3
