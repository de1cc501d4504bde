"""How well does one input layer alone find the label's non-zero cells? (issue 10)

    .venv/bin/python benchmarks/layer_roc.py --data DATA [--vtd high] [--samples 200] \
        [--layers sbr,specular,specular2] [--json docs/scar/diagnostics/layer_roc_high.json]

For a random sample of held-out validation links (seed 0; the LiDAR regenerated), each layer is
computed as the scar node computes it (``features.extra_layers``), pooled from the 80 x 80 feature
grid to the 10 x 10 label grid by the sum and by the maximum of its 8 x 8 sub-cells, and scored
as a per-cell detector of the label's non-zero cells (round(xi * area) >= 1): ROC AUC and recall at
1 % and 5 % false alarms (``scar_roc.roc_row``). No model, no fitting: what the layer carries on
worlds nobody trained on. The per-link time of each layer is printed beside it.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--layers", default="sbr,specular,specular2")
    ap.add_argument("--json")
    args = ap.parse_args()

    from scar_roc import roc_row, scene_split
    from somv2v.scar import raylaunch, specular
    from somv2v.scar.features import FeatureConfig, check_layers, extra_layers, label_cell_area
    from somv2v.world.dataset import is_multiscene, scene_names

    root, g, s = Path(args.data), FeatureConfig().grid, FeatureConfig().label_grid
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    layers = check_layers(args.layers.split(","))
    specular.warm_up()
    raylaunch.warm_up()
    names = scene_names(root, "val")
    d, store = scene_split(root, args.vtd, "val", names, args.samples, points=True)
    k = g // s
    pooled = {(x, p): [] for x in layers for p in ("sum", "max")}
    secs = {x: 0.0 for x in layers}
    pos = []
    for i in range(len(d["labels"])):
        box, tx, rx = d["boxes"][i], d["tx_pos"][i], d["rx_pos"][i]
        pts = store.valid(i)
        for x in layers:
            t0 = time.perf_counter()
            m = extra_layers(d["features"][i][0].astype(np.float32), box, tx, rx, (x,), pts, store.around(i))[0].astype(np.float64)
            secs[x] += time.perf_counter() - t0
            blocks = m.reshape(s, k, s, k)
            pooled[(x, "sum")].append(blocks.sum((1, 3)).ravel())
            pooled[(x, "max")].append(blocks.max((1, 3)).ravel())
        pos.append((np.rint(d["labels"][i] * label_cell_area(box, s)) >= 1).ravel())
    pos = np.concatenate(pos)
    # ties (many cells score exactly 0) are broken at random, so a recall at a fixed false-alarm rate is defined
    jitter = 1e-9 * np.random.default_rng(0).random(len(pos))
    res = {"vtd": args.vtd, "samples": len(d["labels"]), "positive_cells": float(pos.mean()), "rows": {}}
    print(f"{args.vtd} VTD, {len(d['labels'])} held-out validation links, {100 * pos.mean():.2f} % non-zero cells")
    for (x, p), v in pooled.items():
        r = roc_row(np.concatenate(v) + jitter, pos)
        r["ms_per_link"] = 1000 * secs[x] / len(d["labels"])
        res["rows"][f"{x}/{p}"] = r
        print(f"  {x:<10} {p}: AUC {r['auc']:.3f}  recall@FA1% {100 * r['recall_at_fa_1pct']:5.1f}  "
              f"recall@FA5% {100 * r['recall_at_fa_5pct']:5.1f}   ({r['ms_per_link']:.2f} ms a link)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
