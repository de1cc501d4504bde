"""How much of the label do per-cell LiDAR features carry? A gradient-boosted probe (issue 10).

    .venv/bin/python benchmarks/scar_cell_probe.py --data DATA [--vtd high] [--train 2500] [--val 800] \
        [--json docs/scar/diagnostics/cell_probe_high.json]

For every label cell (10 x 10 per link) it aggregates the 8 x 8 feature cells under it into a few
numbers, fits scikit-learn's HistGradientBoostingClassifier (non-zero cell or not) on a subsample
of the training scenes' training split, and reports, on the held-out validation scenes, the area
under the ROC curve and the recall at 1 % and 5 % false alarms, for nested feature groups:
- ``paper``: occupied sub-cells, density sum, maximum and mean height, minimum position
  encoding, the 3 x 3 neighbourhood's occupied sub-cells, the link distance;
- ``+geometry``: minimum excess path length, antenna mark, cell width and height;
- ``+specular``: sub-cells with a first-order specular residual under 0.05 / 0.1 / 0.2, its
  minimum, the neighbourhood's count (``somv2v.scar.specular``);
- ``+specular2``: the same for the second-order residual.

It is a probe, not a model the system runs: a per-cell classifier that sees the same LiDAR as
ScaR shows what the inputs allow on worlds it never saw, beside what the SegNet reaches
(``benchmarks/scar_fit_gap.py``). The test scenes are never read.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

GROUPS = ("paper", "+geometry", "+specular", "+specular2")


def cell_features(d, store, progress=False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X [N*100, F], y [N*100], group index [F]) of the samples of split ``d``."""
    from tqdm import tqdm

    from somv2v.scar.features import extra_layers, label_cell_area
    from somv2v.scar.specular import first_order_residual, second_order_residual, surface_stats
    X, Y = [], []
    for i in tqdm(range(len(d["labels"])), desc="cell features", disable=not progress, mininterval=5):
        pts = store.valid(i)
        box = np.asarray(d["boxes"][i], np.float32).astype(np.float64)
        tx = np.asarray(d["tx_pos"][i], np.float32).astype(np.float64)
        rx = np.asarray(d["rx_pos"][i], np.float32).astype(np.float64)
        n, mx, my, th = surface_stats(np.asarray(pts, np.float32), box, 80)
        m1 = first_order_residual(n, th, box, tx, rx, 80)
        m2 = second_order_residual(n, mx, my, th, box, tx, rx, 80)
        f = np.asarray(d["features"][i], np.float32)
        ex = extra_layers(f[0], box, tx, rx, ("excess", "antennas"))
        occ = f[0] > 0
        r = lambda a: a.reshape(10, 8, 10, 8)  # noqa: E731  (label cell, sub-cell)

        def nb(a):  # 3 x 3 neighbourhood sum of a label-cell map
            p = np.pad(a, 1)
            return sum(p[1 + u:11 + u, 1 + v:11 + v] for u in (-1, 0, 1) for v in (-1, 0, 1))
        occn = r(occ).sum((1, 3))
        cols = {"paper": [occn, r(f[0]).sum((1, 3)), r(f[1]).max((1, 3)), r(np.where(occ, f[1], 0)).mean((1, 3)),
                          r(f[2]).min((1, 3)), nb(occn), np.full((10, 10), np.hypot(*(tx[:2] - rx[:2])))],
                "+geometry": [r(ex[0]).min((1, 3)), r(ex[1]).max((1, 3)), np.full((10, 10), (box[2] - box[0]) / 10),
                              np.full((10, 10), (box[3] - box[1]) / 10)]}
        for name, m in (("+specular", m1), ("+specular2", m2)):
            c = [r(occ & (m < t)).sum((1, 3)) for t in (0.05, 0.1, 0.2)]
            cols[name] = c + [r(np.where(occ, m, 1.0)).min((1, 3)), nb(c[2])]
        X.append(np.stack([c for g in GROUPS for c in cols[g]], -1).reshape(100, -1))
        Y.append((np.rint(d["labels"][i] * label_cell_area(box, 10)) >= 1).ravel())
        if i == 0:
            group = np.array([k for k, g in enumerate(GROUPS) for _ in cols[g]])
    return np.concatenate(X), np.concatenate(Y), group


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--train", type=int, default=2500, help="training-scene samples (links) to fit on")
    ap.add_argument("--val", type=int, default=800, help="held-out validation samples to score")
    ap.add_argument("--json")
    args = ap.parse_args()

    from sklearn.ensemble import HistGradientBoostingClassifier

    from scar_roc import roc_row, scene_split
    from somv2v.world.dataset import is_multiscene, scene_names

    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")

    def get(split, role, n):
        d, store = scene_split(root, args.vtd, split, scene_names(root, role),
                               n, points=True)
        return cell_features(d, store, progress=True)

    Xt, Yt, group = get("train", "train", args.train)
    Xv, Yv, _ = get("val", "val", args.val)
    res = {"vtd": args.vtd, "train_samples": args.train, "val_samples": args.val, "rows": {}}
    print(f"{args.vtd} VTD: fit on {len(Yt) // 100} training-scene links, scored on {len(Yv) // 100} "
          f"held-out validation links ({100 * Yv.mean():.1f} % non-zero cells)")
    for k, name in enumerate(GROUPS):
        cols = group <= k
        clf = HistGradientBoostingClassifier(max_iter=200, learning_rate=0.1, l2_regularization=1.0,
                                             random_state=0).fit(Xt[:, cols], Yt)
        row = {}
        for part, X, Y in (("train", Xt, Yt), ("heldout_val", Xv, Yv)):
            row[part] = roc_row(clf.predict_proba(X[:, cols])[:, 1], Y)
        res["rows"][name] = row
        h, t = row["heldout_val"], row["train"]
        print(f"  {name:<11} held-out AUC {h['auc']:.3f}  recall@FA1% {100 * h['recall_at_fa_1pct']:5.1f}  "
              f"recall@FA5% {100 * h['recall_at_fa_5pct']:5.1f}   (train AUC {t['auc']:.3f}, "
              f"recall@FA1% {100 * t['recall_at_fa_1pct']:5.1f})", flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
