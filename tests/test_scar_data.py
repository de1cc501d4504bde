"""Reverse-link twins and frozen stretches (issue 10, item 1/5), on hand-made samples."""

import numpy as np
import pytest

from somv2v.errors import SomError
from somv2v.scar.data import frozen_snapshots, reverse_links, static_links, thin_frozen


def _samples(snapshots=(1, 2), speeds=None):
    """Links A->B, B->A, A->C per snapshot; B->A has the same features and box as A->B."""
    pos = {"A": [0.0, 0, 1.75], "B": [30.0, 0, 1.75], "C": [0.0, 40, 1.75]}
    rows = []
    for s in snapshots:
        for k, (t, r) in enumerate((("A", "B"), ("B", "A"), ("A", "C"))):
            f = np.full((3, 8, 8), float(s * 10 + (0 if k < 2 else 5)), np.float16)
            lab = np.zeros((10, 10), np.float32)
            lab[1, 1] = 0.2
            if k == 1:
                lab[2, 2] = 0.4  # the twin's noisy label
            v = (speeds or {}).get(s, 5.0)
            rows.append(dict(features=f, labels=lab, boxes=np.array([0, 0, 30, 40], np.float32),
                             tx_pos=np.array(pos[t], np.float32), rx_pos=np.array(pos[r], np.float32),
                             tx_vel=np.array([v, 0, 0], np.float32), rx_vel=np.array([0, v, 0], np.float32),
                             snapshot=s, link=k, vtd=0, scene=""))
    d = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
    d["scene"] = d["scene"].astype(object)
    return d


def test_reverse_twins_are_dropped_or_merged_with_a_reciprocal_label():
    d = _samples()
    assert reverse_links(d, "keep")[0] is d
    for mode, want in (("drop", 0.0), ("max", 0.4), ("mean", 0.2)):
        out, st = reverse_links(d, mode)
        assert len(out["labels"]) == 4 and out["link"].tolist() == [0, 2, 0, 2]
        assert st == {"pairs": 2, "label_differs": 2, "features_differ": 0}
        assert out["labels"][0][2, 2] == pytest.approx(want) and out["labels"][0][1, 1] == pytest.approx(0.2)
    d["features"][1] += 1  # twins whose features differ are both kept
    out, st = reverse_links(d, "max")
    assert len(out["labels"]) == 5 and st["features_differ"] == 1
    with pytest.raises(SomError, match="reverse-link mode"):
        reverse_links(d, "union")


def test_frozen_stretches_are_thinned_and_moving_snapshots_kept():
    snaps = tuple(range(1, 11))
    speeds = {s: 0.0 for s in (3, 4, 5, 6, 7, 9)}  # frozen runs 3-7 and 9
    d = _samples(snaps, speeds)
    assert static_links(d).sum() == 6 * 3
    assert frozen_snapshots(d).reshape(-1, 3)[:, 0].tolist() == [s in speeds for s in snaps]
    out, dropped = thin_frozen(d, 2)
    assert sorted(set(out["snapshot"].tolist())) == [1, 2, 3, 5, 7, 8, 9, 10]
    assert dropped == 2 * 3
    assert thin_frozen(d, 1)[1] == 0


def test_frozen_runs_follow_the_stored_snapshots_not_consecutive_numbers():
    # A dataset built with --every 50 stores snapshots 50 apart. Before: a run needed snapshot
    # numbers 1 apart, so each frozen snapshot was a run of one and --frozen-stride thinned
    # nothing (0 of the reference dataset's 2160 frozen training samples).
    snaps = tuple(range(1, 502, 50))  # 1, 51, ..., 501
    speeds = {s: 0.0 for s in (101, 151, 201, 251, 401)}  # runs 101-251 and 401
    d = _samples(snaps, speeds)
    out, dropped = thin_frozen(d, 2)
    assert sorted(set(out["snapshot"].tolist())) == [1, 51, 101, 201, 301, 351, 401, 451, 501]
    assert dropped == 2 * 3
    # a moving snapshot between two frozen ones ends the run
    out, dropped = thin_frozen(_samples(snaps, {s: 0.0 for s in (101, 201)}), 2)
    assert dropped == 0
