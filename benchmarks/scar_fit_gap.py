"""Does a ScaR checkpoint under- or over-fit? Its ROC on the training scenes against the held-out ones.

    .venv/bin/python benchmarks/scar_fit_gap.py --checkpoint runs/X/best.pt --data DATA \
        [--vtd high] [--samples 1500] [--json docs/scar/diagnostics/X_fit_gap.json]

Prints, for one VTD, the area under the ROC curve and the recall of the label non-zero cells
(round(xi * area) >= 1) at 1 % and 5 % false alarms, on a random subsample of
- the training split of the training scenes (what the model was fitted on),
- the validation split of the training scenes (same worlds, other snapshots),
- the validation split of the held-out validation scenes (worlds never trained on).
A model whose training figure is no better than its held-out one is short of capacity or of
inputs, not of generalisation; that decides what to try next (issue 10). The test scenes are
never read.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--samples", type=int, default=1500)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json")
    args = ap.parse_args()

    import torch

    from scar_roc import cell_scores, roc_row, scene_split
    from somv2v.scar.features import POINT_LAYERS, label_cell_area
    from somv2v.scar.train import load_checkpoint
    from somv2v.world.dataset import is_multiscene, scene_names

    torch.set_num_threads(args.threads)
    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    model, ck = load_checkpoint(Path(args.checkpoint))
    layers, head = list(model.config.layers), model.config.head
    res = {"checkpoint": args.checkpoint, "vtd": args.vtd, "head": head, "layers": layers, "rows": {}}
    for split, role in (("train", "train"), ("val", "train"), ("val", "val")):
        names = scene_names(root, role)
        d, pts = scene_split(root, args.vtd, split, names, args.samples, any(x in POINT_LAYERS for x in layers))
        s = cell_scores(model, d, pts)
        area = label_cell_area(d["boxes"], d["labels"].shape[-1])[:, None, None]
        pos = (np.rint(d["labels"] * area) >= 1).ravel()
        name = f"{split} split, {role} scenes"
        res["rows"][name] = r = {**roc_row(s.ravel(), pos), "samples": int(len(d["labels"]))}
        print(f"{name:<28} AUC {r['auc']:.3f}  recall@FA1% {100 * r['recall_at_fa_1pct']:5.1f}  "
              f"recall@FA5% {100 * r['recall_at_fa_5pct']:5.1f}  ({r['samples']} samples)", flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
