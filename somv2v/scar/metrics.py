"""ScaR metrics as in the paper (Sec. VI-A): P_cla with its four-way breakdown, and P_reg.

What counts as a non-zero prediction: the channel model turns a predicted density xi into
round(xi * cell area) scatterers (Sec. IV-A), so a cell is predicted non-zero when that
number is at least 1. A label cell is non-zero when it holds at least one scatterer.

- P_cla = (N_z + N_nz) / number of cells, over all test cells.
- Breakdown (fractions of all cells): ``0_0`` (label 0, predicted 0), ``nz_nz`` (both
  non-zero), ``nz_0`` (label non-zero, predicted 0: a missed scatterer cell), ``0_nz``
  (label 0, predicted non-zero: a spurious one). The paper's Fig. 10 shows the same four.
- P_reg = 1 - sum |d_p - d_g| / sum d_g, the paper's "accuracy of scatterer density in
  grids containing scatterers": summed over the cells whose label is non-zero.
  ``p_reg_all`` sums over every cell, so spurious predictions count against it too.
- ``p_reg_count``: the same in counts, with the predicted count round(xi * cell area) that
  the channel model places, against the label's scatterer count: densities weigh a short
  link's cell up to ~400x more than a long link's, counts weigh every scatterer alike.
- ``recall``: label non-zero cells predicted non-zero; ``false_alarm``: label-zero cells
  predicted non-zero (of the label-zero cells).
- ``gt0``: P_cla, its breakdown, recall and false alarms under the paper's rule, where a cell
  is non-zero when its density is > 0 (a label cell is non-zero under both rules alike).
"""

from __future__ import annotations

import numpy as np

from somv2v.scar.features import label_cell_area


def predicted_counts(density: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """round(xi * cell area) per cell: [N, s, s] from densities [N, s, s] and boxes [N, 4]."""
    s = density.shape[-1]
    area = label_cell_area(boxes, s)[:, None, None]
    return np.rint(np.asarray(density, np.float64) * area)


def _classification(pn: np.ndarray, gn: np.ndarray) -> dict:
    n = max(pn.size, 1)
    b = {"0_0": float((~gn & ~pn).sum() / n), "nz_nz": float((gn & pn).sum() / n),
         "nz_0": float((gn & ~pn).sum() / n), "0_nz": float((~gn & pn).sum() / n)}
    pos, neg = gn.sum(), (~gn).sum()
    return {"p_cla": b["0_0"] + b["nz_nz"], "breakdown": b,
            "recall": float((gn & pn).sum() / pos) if pos else float("nan"),
            "false_alarm": float((~gn & pn).sum() / neg) if neg else float("nan")}


def scar_metrics(pred: np.ndarray, label: np.ndarray, boxes: np.ndarray) -> dict:
    pred = np.asarray(pred, np.float64)
    label = np.asarray(label, np.float64)
    if pred.shape != label.shape:
        raise ValueError(f"prediction shape {pred.shape} != label shape {label.shape}")
    pc, gc = predicted_counts(pred, boxes), predicted_counts(label, boxes)
    pn, gn = pc >= 1, gc >= 1
    err = np.abs(pred - label)
    gsum, csum = label[gn].sum(), gc[gn].sum()
    out = _classification(pn, gn)
    out.update({
        "p_reg": float(1.0 - err[gn].sum() / gsum) if gsum > 0 else float("nan"),
        "p_reg_all": float(1.0 - err.sum() / label.sum()) if label.sum() > 0 else float("nan"),
        "p_reg_count": float(1.0 - np.abs(pc - gc)[gn].sum() / csum) if csum > 0 else float("nan"),
        "gt0": _classification(pred > 0, gn),
        "samples": int(pred.shape[0]),
        "label_nonzero_fraction": float(gn.mean()) if gn.size else float("nan"),
    })
    return out


def occupancy_density(train_features: np.ndarray, train_labels: np.ndarray, label_grid: int = 10) -> float:
    """The occupancy baseline's one density: the mean label density of the LiDAR-occupied label cells."""
    occ = lidar_occupancy(train_features, label_grid)
    lab = np.asarray(train_labels, np.float64)
    return float(lab[occ].mean()) if occ.any() else 0.0


def occupancy_predictor(dens: float, label_grid: int = 10):
    def predict(features: np.ndarray) -> np.ndarray:
        return lidar_occupancy(features, label_grid) * dens

    return predict


def occupancy_baseline(train_features: np.ndarray, train_labels: np.ndarray, label_grid: int = 10):
    """The non-learned baseline: scatterers wherever the LiDAR has points.

    Fitted on the training split: one density, the mean label density over the label cells
    whose 8 x 8 block of the LiDAR density map holds any point. Predicts that density in
    every occupied cell of a test sample and zero elsewhere. Returns (predict, density).
    Training records the density in the model's metadata, so evaluation needs no train split.
    """
    dens = occupancy_density(train_features, train_labels, label_grid)
    return occupancy_predictor(dens, label_grid), dens


def lidar_occupancy(features: np.ndarray, label_grid: int = 10) -> np.ndarray:
    """Label cells whose block of the LiDAR density map holds at least one point: [N, s, s]."""
    d = np.asarray(features[:, 0], np.float32)
    n, g, _ = d.shape
    k = g // label_grid
    return d.reshape(n, label_grid, k, label_grid, k).max(axis=(2, 4)) > 0
