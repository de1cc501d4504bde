"""Is the SegNet the bottleneck, or the layers? A per-cell gradient-boosted combiner of the pooled layers (issue 10)

    .venv/bin/python benchmarks/cell_combiner.py --data DATA [--checkpoint runs/R/best.pt] \
        [--train-samples 1200] [--val-samples 300] [--json docs/scar/diagnostics/cell_combiner.json]

Why: on held-out validation scenes the shipped network's recall at 1 % false alarms (58-65 %) is what
the ``sbr_image`` layer alone reaches (61-66 %, ``benchmarks/layer_roc.py``), and the cells it misses
are the ones no layer scores (``benchmarks/label_cells_unscored.py``). If the network adds nothing to
its best input, a model that sees only the pooled layers of one label cell should do as well. This
fits one: for every label cell, the sum and the maximum of each input channel over its 8 x 8
sub-cells (the paper's 3 maps and the extra layers, computed as the scar node computes them), plus
the cell's geometry (distances to Tx, Rx and the LoS segment, the link distance, the cell's area), into
scikit-learn's HistGradientBoostingClassifier (non-zero cell: round(xi * area) >= 1).

Protocol: fitted on ``--train-samples`` random links per VTD of the training scenes, early-stopped on
a 10 % slice of them, scored on ``--val-samples`` random links per VTD of the held-out *validation*
scenes only (the test scenes are not read). Beside it, on the same validation cells: each layer alone
(pooled sum) and, with ``--checkpoint``, the network's occupancy probability. Printed per VTD: ROC AUC
and recall at 1 % false alarms (``scar_roc.roc_row``), and the combiner's feature importances
(permutation, on the validation cells). For the combiner, ``sbr_image`` and the network: where their
errors lie at the 1 % false-alarm cut (``at_cut``): the share of the false alarms in a cell next to a
non-zero one (a vertex put one cell off), and of the missed non-zero cells those scored 0 (no path
reached them) and those scored under the cut.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def cell_rows(d: dict, store, layers) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(features [links * s * s, F], non-zero [links * s * s], feature names) of one split's links."""
    from tqdm import tqdm

    from somv2v.scar.features import FEATURE_LAYERS, FeatureConfig, extra_layers, label_cell_area
    from somv2v.scar.metrics import predicted_counts
    g, s = FeatureConfig().grid, FeatureConfig().label_grid
    k = g // s
    names = [f"{c}/{p}" for c in ("lidar0", "lidar1", "lidar2") for p in ("sum", "max")]
    names += [f"{x}{j}/{p}" for x in layers for j in range(FEATURE_LAYERS[x]) for p in ("sum", "max")]
    names += ["d_tx", "d_rx", "d_los", "link_d", "cell_area", "excess_m"]
    rows = []
    for i in tqdm(range(len(d["labels"])), desc="layers", unit="link", leave=False):
        box, tx, rx = d["boxes"][i], d["tx_pos"][i], d["rx_pos"][i]
        maps3 = d["features"][i].astype(np.float32)
        extra = extra_layers(maps3[0], box, tx, rx, tuple(layers), store.valid(i), store.around(i)).astype(np.float64)
        m = np.concatenate([maps3.astype(np.float64), extra]).reshape(-1, s, k, s, k)
        pooled = np.stack([m.sum((2, 4)), m.max((2, 4))], axis=1).reshape(-1, s * s)   # [2C, s*s]
        x0, y0, x1, y1 = box
        cx = x0 + (np.arange(s) + 0.5) * (x1 - x0) / s
        cy = y0 + (np.arange(s) + 0.5) * (y1 - y0) / s
        px, py = np.meshgrid(cx, cy, indexing="ij")   # label[ix, iy], as scatterer_label bins them
        c = np.stack([px.ravel(), py.ravel()], 1)
        a, b = tx[:2].astype(np.float64), rx[:2].astype(np.float64)
        d_tx, d_rx = np.linalg.norm(c - a, axis=1), np.linalg.norm(c - b, axis=1)
        ab = b - a
        t = np.clip(((c - a) @ ab) / max(ab @ ab, 1e-9), 0, 1)
        d_los = np.linalg.norm(c - (a + t[:, None] * ab), axis=1)
        link_d = float(np.linalg.norm(ab))
        geo = np.stack([d_tx, d_rx, d_los, np.full(s * s, link_d),
                        np.full(s * s, float(label_cell_area(box, s))), d_tx + d_rx - link_d])
        rows.append(np.concatenate([pooled, geo]).T)
    pos = (predicted_counts(d["labels"], d["boxes"]) >= 1).reshape(-1)
    return np.concatenate(rows).astype(np.float32), pos, names


def at_cut(score: np.ndarray, pos: np.ndarray, links: int, s: int, jitter: np.ndarray, fa: float = 0.01) -> dict:
    """Errors at the cut that leaves ``fa`` of the zero cells above it (scores and labels [links * s * s];
    ``jitter`` breaks the ties, a score of exactly 0 still counts as none)."""
    from scipy.ndimage import binary_dilation
    cut = np.quantile((score + jitter)[~pos], 1 - fa)
    hit = (score + jitter > cut).reshape(links, s, s)
    p = pos.reshape(links, s, s)
    near = np.stack([binary_dilation(x, np.ones((3, 3), bool)) for x in p]) & ~p
    fa_cells, miss = hit & ~p, p & ~hit
    zero = (score.reshape(links, s, s) <= 0) & miss
    return {"cut": float(cut), "false_alarms_per_link": float(fa_cells.sum() / links),
            "false_alarms_next_to_a_nonzero_cell": float((fa_cells & near).sum() / max(fa_cells.sum(), 1)),
            "missed_scored_zero": float(zero.sum() / max(p.sum(), 1)),
            "missed_scored_under_cut": float((miss & ~zero).sum() / max(p.sum(), 1))}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high,medium,low")
    ap.add_argument("--layers", default="specular,specular2,sbr,sbr_image,sbr_low,antennas,excess")
    ap.add_argument("--train-samples", type=int, default=1200, help="random training links per VTD")
    ap.add_argument("--val-samples", type=int, default=300, help="random held-out validation links per VTD")
    ap.add_argument("--checkpoint", help="an occ-count checkpoint to score on the same validation cells")
    ap.add_argument("--json")
    args = ap.parse_args()

    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.inspection import permutation_importance

    from scar_roc import cell_scores, roc_row, roc_text, scene_split
    from somv2v.errors import SomError
    from somv2v.scar import raylaunch, specular
    from somv2v.scar.features import check_layers
    from somv2v.world.dataset import is_multiscene, scene_names

    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    try:
        layers = check_layers(args.layers.split(","))
    except SomError as e:
        raise SystemExit(str(e))
    specular.warm_up()
    raylaunch.warm_up()
    model = None
    if args.checkpoint:
        import torch

        from somv2v.scar.train import load_checkpoint
        torch.set_num_threads(1)
        model, _ = load_checkpoint(Path(args.checkpoint))
        if model.config.head != "occ-count":
            raise SystemExit(f"{args.checkpoint}: not an occ-count checkpoint")
    vtds = args.vtd.split(",")
    t0 = time.perf_counter()
    xs, ys = [], []
    for vtd in vtds:
        d, store = scene_split(root, vtd, "train", scene_names(root, "train"), args.train_samples, points=True)
        x, y, names = cell_rows(d, store, layers)
        xs.append(x)
        ys.append(y)
        print(f"train {vtd}: {len(d['labels'])} links, {100 * y.mean():.2f} % non-zero cells "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    x_tr, y_tr = np.concatenate(xs), np.concatenate(ys)
    clf = HistGradientBoostingClassifier(max_iter=400, learning_rate=0.1, max_leaf_nodes=31,
                                         early_stopping=True, validation_fraction=0.1, n_iter_no_change=20,
                                         random_state=0)
    clf.fit(x_tr, y_tr)
    print(f"combiner: {clf.n_iter_} boosting rounds on {len(y_tr)} training cells "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    res = {"data": str(root), "layers": list(layers), "features": names, "train_cells": int(len(y_tr)),
           "rounds": int(clf.n_iter_), "checkpoint": args.checkpoint, "vtd": {}}
    jitter = np.random.default_rng(0)
    xv_all, yv_all = [], []
    for vtd in vtds:
        d, store = scene_split(root, vtd, "val", scene_names(root, "val"), args.val_samples, points=True)
        x, y, _ = cell_rows(d, store, layers)
        xv_all.append(x)
        yv_all.append(y)
        j = 1e-9 * jitter.random(len(y))   # ties broken at random, as layer_roc
        row = {"links": len(d["labels"]), "positive_cells": float(y.mean()),
               "combiner": roc_row(clf.predict_proba(x)[:, 1] + j, y)}
        for x_name in ("sbr_image0/sum", "sbr_low0/sum", "sbr0/sum", "specular0/sum"):
            if x_name in names:
                row[x_name] = roc_row(x[:, names.index(x_name)] + j, y)
        if model is not None:
            net = cell_scores(model, d, store).reshape(-1)
            row["network"] = roc_row(net + j, y)
            row["_net"] = net
        s_grid = d["labels"].shape[-1]
        row["at_cut"] = {"combiner": at_cut(clf.predict_proba(x)[:, 1], y, len(d["labels"]), s_grid, j),
                         "sbr_image0/sum": at_cut(x[:, names.index("sbr_image0/sum")], y, len(d["labels"]), s_grid, j)
                         if "sbr_image0/sum" in names else None}
        if model is not None:
            row["at_cut"]["network"] = at_cut(row.pop("_net"), y, len(d["labels"]), s_grid, j)
        res["vtd"][vtd] = row
        print(f"val {vtd}: {row['links']} links, {100 * y.mean():.2f} % non-zero cells")
        for k, r in row.items():
            if isinstance(r, dict) and "auc" in r:
                print(f"  {k:<16} {roc_text(r)}")
        for k, c in row["at_cut"].items():
            if c:
                print(f"  at the 1 % cut, {k:<16} {c['false_alarms_per_link']:.2f} false alarms a link, "
                      f"{100 * c['false_alarms_next_to_a_nonzero_cell']:.0f} % of them next to a non-zero cell; "
                      f"missed: {100 * c['missed_scored_zero']:.1f} % of the non-zero cells scored 0, "
                      f"{100 * c['missed_scored_under_cut']:.1f} % under the cut")
    xv, yv = np.concatenate(xv_all), np.concatenate(yv_all)
    imp = permutation_importance(clf, xv, yv, scoring="roc_auc", n_repeats=3, random_state=0)
    order = np.argsort(-imp.importances_mean)
    res["importance_auc_drop"] = {names[i]: float(imp.importances_mean[i]) for i in order}
    print("permutation importance (validation ROC AUC drop): " +
          ", ".join(f"{names[i]} {imp.importances_mean[i]:.4f}" for i in order[:12]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
