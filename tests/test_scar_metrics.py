"""ScaR metrics against hand-computed cases, and the non-learned baseline."""

import numpy as np
import pytest

from somv2v.scar.metrics import lidar_occupancy, occupancy_baseline, predicted_counts, scar_metrics

BOX = np.array([[0.0, 0.0, 20.0, 10.0]])  # label cells of 2 m x 1 m = 2 m^2


def _grid(cells):
    g = np.zeros((1, 10, 10))
    for (i, j), v in cells.items():
        g[0, i, j] = v
    return g


def test_non_zero_means_at_least_one_scatterer_after_rounding():
    d = _grid({(0, 0): 0.26, (0, 1): 0.24, (0, 2): 1.0})  # 0.52, 0.48, 2 scatterers
    assert predicted_counts(d, BOX)[0, 0, :3].tolist() == [1, 0, 2]


def test_p_cla_breakdown_and_p_reg_by_hand():
    label = _grid({(0, 0): 1.0, (1, 1): 0.5, (2, 2): 1.5})  # 2, 1, 3 scatterers
    pred = _grid({(0, 0): 0.75, (1, 1): 0.1, (5, 5): 0.5})  # hit, miss (0.2 -> 0), spurious
    m = scar_metrics(pred, label, BOX)
    b = m["breakdown"]
    assert b["nz_nz"] == pytest.approx(1 / 100)
    assert b["nz_0"] == pytest.approx(2 / 100)  # (1,1) rounds to 0, (2,2) predicted 0
    assert b["0_nz"] == pytest.approx(1 / 100)
    assert b["0_0"] == pytest.approx(96 / 100)
    assert m["p_cla"] == pytest.approx(97 / 100)
    # P_reg over the label's non-zero cells: |0.75-1| + |0.1-0.5| + |0-1.5| = 2.15 over 3.0
    assert m["p_reg"] == pytest.approx(1 - 2.15 / 3.0)
    # over all cells the spurious 0.5 counts too
    assert m["p_reg_all"] == pytest.approx(1 - 2.65 / 3.0)


def test_perfect_prediction():
    label = _grid({(3, 4): 2.0, (9, 9): 0.5})
    m = scar_metrics(label.copy(), label, BOX)
    assert m["p_cla"] == 1.0 and m["p_reg"] == 1.0 and m["p_reg_all"] == 1.0


def test_shape_mismatch_is_rejected():
    with pytest.raises(ValueError, match="shape"):
        scar_metrics(np.zeros((1, 10, 10)), np.zeros((2, 10, 10)), BOX)


def test_occupancy_baseline_uses_lidar_blocks_and_training_mean():
    feats = np.zeros((2, 3, 80, 80), np.float32)
    feats[0, 0, 0, 0] = 5.0  # a point in label cell (0, 0) of sample 0
    feats[1, 0, 79, 79] = 1.0  # and in (9, 9) of sample 1
    labels = np.zeros((2, 10, 10))
    labels[0, 0, 0] = 0.4
    labels[1, 9, 9] = 0.2
    occ = lidar_occupancy(feats)
    assert occ[0, 0, 0] and occ[1, 9, 9] and occ.sum() == 2
    predict, dens = occupancy_baseline(feats, labels)
    assert dens == pytest.approx(0.3)
    p = predict(feats)
    assert p[0, 0, 0] == pytest.approx(0.3) and p[0].sum() == pytest.approx(0.3)


def test_both_non_zero_rules_recall_false_alarms_and_counts_by_hand():
    label = _grid({(0, 0): 1.0, (1, 1): 0.5, (2, 2): 1.5})  # 2, 1, 3 scatterers (cells of 2 m^2)
    pred = _grid({(0, 0): 0.75, (1, 1): 0.1, (5, 5): 0.5, (6, 6): 0.2})  # 1.5->2, 0.2->0, 1 spurious, 0.4->0
    m = scar_metrics(pred, label, BOX)
    assert m["recall"] == pytest.approx(1 / 3)  # only (0, 0) survives the rounding
    assert m["false_alarm"] == pytest.approx(1 / 97)  # (5, 5) among the 97 label-zero cells
    z = m["gt0"]  # the paper's rule: any density > 0 is non-zero
    assert z["recall"] == pytest.approx(2 / 3) and z["false_alarm"] == pytest.approx(2 / 97)
    # 2 hits, 1 miss, 2 spurious
    assert z["breakdown"]["nz_nz"] == pytest.approx(2 / 100) and z["p_cla"] == pytest.approx(97 / 100)
    # counts: predicted round(xi * 2) = 2, 0, 0 on the label cells holding 2, 1, 3
    assert m["p_reg_count"] == pytest.approx(1 - (0 + 1 + 3) / 6)
