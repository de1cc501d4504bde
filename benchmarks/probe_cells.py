"""How much of the label a non-CNN model can draw from the same LiDAR features: a probe.

Per label cell, hand-made features (the 8 x 8 block's point count, occupancy, heights and
position encoding; 3 x 3 and 5 x 5 neighbourhood occupancy; the cell's distances to Tx and Rx;
link length; cell size; cell index) feed scikit-learn's HistGradientBoostingRegressor, trained on
the scatterer count per cell of the training split and scored on the test split with the same
metrics as `somv2v evaluate`. It uses the antenna positions, which the CNN only sees through
the position-encoding map. A reference for the CNN, not a shipped predictor.

    .venv/bin/python benchmarks/probe_cells.py --data data --vtd high
"""

import argparse
import time
from pathlib import Path

import numpy as np


def cell_features(d: dict) -> np.ndarray:
    f = d["features"].astype(np.float32)
    box = d["boxes"].astype(np.float64)
    tx, rx = d["tx_pos"].astype(np.float64), d["rx_pos"].astype(np.float64)
    n, g, s = len(f), f.shape[-1], d["labels"].shape[-1]
    k = g // s
    counts = f[:, 0] * (((box[:, 2] - box[:, 0]) * (box[:, 3] - box[:, 1])) / g**2)[:, None, None]
    occ = counts > 0

    def block(a, fn):
        return fn(a.reshape(n, s, k, s, k), axis=(2, 4))

    def neigh(a, r):
        p = np.pad(a, ((0, 0), (r, r), (r, r)))
        return sum(p[:, i:i + s, j:j + s] for i in range(2 * r + 1) for j in range(2 * r + 1))

    c_sum, o_frac = block(counts, np.sum), block(occ.astype(np.float32), np.mean)
    h_max = block(f[:, 1], np.max)
    h_mean = block(f[:, 1], np.sum) / np.maximum(block(occ, np.sum), 1)
    pe = block(np.where(occ, f[:, 2], 1e9), np.min)
    pe = np.where(pe > 1e8, -1, pe)
    lw, lh = (box[:, 2] - box[:, 0]) / s, (box[:, 3] - box[:, 1]) / s
    cx = box[:, 0, None] + (np.arange(s)[None] + 0.5) * lw[:, None]
    cy = box[:, 1, None] + (np.arange(s)[None] + 0.5) * lh[:, None]
    CX, CY = np.broadcast_to(cx[:, :, None], (n, s, s)), np.broadcast_to(cy[:, None, :], (n, s, s))
    dt = np.hypot(CX - tx[:, 0, None, None], CY - tx[:, 1, None, None])
    dr = np.hypot(CX - rx[:, 0, None, None], CY - rx[:, 1, None, None])
    D = np.linalg.norm(tx - rx, axis=1)

    def per_link(v):
        return np.broadcast_to(v[:, None, None], (n, s, s))

    ii = np.broadcast_to(np.arange(s)[None, :, None], (n, s, s))
    jj = np.broadcast_to(np.arange(s)[None, None, :], (n, s, s))
    cols = [c_sum, o_frac, h_max, h_mean, pe, neigh(c_sum, 1), neigh(o_frac, 1), neigh(o_frac, 2),
            np.minimum(dt, dr), np.maximum(dt, dr), dt + dr - per_link(D), per_link(D), per_link(lw * lh),
            per_link(lw), per_link(lh), ii, jj, per_link(c_sum.sum((1, 2)))]
    return np.stack([c.astype(np.float32) for c in cols], -1).reshape(n * s * s, -1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data")
    ap.add_argument("--vtd", default="high")
    args = ap.parse_args()
    from sklearn.ensemble import HistGradientBoostingRegressor

    from somv2v.scar.features import label_cell_area
    from somv2v.scar.metrics import scar_metrics
    from somv2v.world.dataset import load_samples

    keys = ("features", "labels", "boxes", "tx_pos", "rx_pos")
    for vtd in [v for v in args.vtd.split(",") if v]:
        t0 = time.perf_counter()
        tr, te = (load_samples(Path(args.data), vtd, sp, keys=keys) for sp in ("train", "test"))
        a_tr, a_te = label_cell_area(tr["boxes"]), label_cell_area(te["boxes"])
        y = (tr["labels"] * a_tr[:, None, None]).reshape(-1)
        m = HistGradientBoostingRegressor(max_iter=300, max_leaf_nodes=63, random_state=0)
        m.fit(cell_features(tr), y)
        pred = np.clip(m.predict(cell_features(te)), 0, None).reshape(te["labels"].shape) / a_te[:, None, None]
        r = scar_metrics(pred, te["labels"], te["boxes"])
        b = r["breakdown"]
        print(f"[{vtd}] per-cell gradient boosting, test split: P_cla {100 * r['p_cla']:.1f} % "
              f"(0_0 {100 * b['0_0']:.1f} / nz_nz {100 * b['nz_nz']:.1f} / nz_0 {100 * b['nz_0']:.1f} / "
              f"0_nz {100 * b['0_nz']:.1f}), P_reg {100 * r['p_reg']:.1f} %  ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
