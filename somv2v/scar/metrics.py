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
"""

from __future__ import annotations

import numpy as np

from somv2v.scar.features import label_cell_area


def predicted_counts(density: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """round(xi * cell area) per cell: [N, s, s] from densities [N, s, s] and boxes [N, 4]."""
    s = density.shape[-1]
    area = label_cell_area(boxes, s)[:, None, None]
    return np.rint(np.asarray(density, np.float64) * area)


def scar_metrics(pred: np.ndarray, label: np.ndarray, boxes: np.ndarray) -> dict:
    pred = np.asarray(pred, np.float64)
    label = np.asarray(label, np.float64)
    if pred.shape != label.shape:
        raise ValueError(f"prediction shape {pred.shape} != label shape {label.shape}")
    pn = predicted_counts(pred, boxes) >= 1
    gn = predicted_counts(label, boxes) >= 1
    n = pn.size
    b = {"0_0": float((~gn & ~pn).sum() / n), "nz_nz": float((gn & pn).sum() / n),
         "nz_0": float((gn & ~pn).sum() / n), "0_nz": float((~gn & pn).sum() / n)}
    err = np.abs(pred - label)
    gsum = label[gn].sum()
    return {
        "p_cla": b["0_0"] + b["nz_nz"],
        "breakdown": b,
        "p_reg": float(1.0 - err[gn].sum() / gsum) if gsum > 0 else float("nan"),
        "p_reg_all": float(1.0 - err.sum() / label.sum()) if label.sum() > 0 else float("nan"),
        "samples": int(pred.shape[0]),
        "label_nonzero_fraction": float(gn.mean()),
    }


def occupancy_baseline(train_features: np.ndarray, train_labels: np.ndarray, label_grid: int = 10):
    """The non-learned baseline: scatterers wherever the LiDAR has points.

    Fitted on the training split: one density, the mean label density over the label cells
    whose 8 x 8 block of the LiDAR density map holds any point. Predicts that density in
    every occupied cell of a test sample and zero elsewhere. Returns (predict, density).
    """
    occ = lidar_occupancy(train_features, label_grid)
    lab = np.asarray(train_labels, np.float64)
    dens = float(lab[occ].mean()) if occ.any() else 0.0

    def predict(features: np.ndarray) -> np.ndarray:
        return lidar_occupancy(features, label_grid) * dens

    return predict, dens


def lidar_occupancy(features: np.ndarray, label_grid: int = 10) -> np.ndarray:
    """Label cells whose block of the LiDAR density map holds at least one point: [N, s, s]."""
    d = np.asarray(features[:, 0], np.float32)
    n, g, _ = d.shape
    k = g // label_grid
    return d.reshape(n, label_grid, k, label_grid, k).max(axis=(2, 4)) > 0
