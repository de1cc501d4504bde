"""Sweep the occ-count head's occupancy cut on the held-out validation scenes (issue 10).

    .venv/bin/python benchmarks/scar_occ_threshold.py --checkpoint runs/X/best.pt --data DATA \
        [--max-fa 0.01,0.02] [--json out.json]

The cut is not learnt (focal loss gives under-confident probabilities, so 0.5 is not special),
and the paper's P_reg counts only label non-zero cells: it does not see false alarms, so a low
cut raises P_reg while P_cla collapses. This script runs the network once over the held-out
validation scenes (role ``val`` of a multi-scene dataset; never the test split), then, for
every cut, prints recall, false alarms, P_cla and P_reg, and for each ``--max-fa`` the cut with
the best P_reg among those whose false-alarm rate (pooled over the VTDs) stays at or below it.
Export that cut with ``somv2v export CKPT --occ-threshold T``.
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
    ap.add_argument("--vtd", default="high,medium,low")
    ap.add_argument("--max-fa", default="0.01,0.02", help="false-alarm ceilings to pick a cut for")
    ap.add_argument("--cuts", default=",".join(f"{c:.2f}" for c in np.arange(0.05, 0.96, 0.05)))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import torch

    from scar_roc import scene_split
    from somv2v.scar.features import POINT_LAYERS, label_cell_area
    from somv2v.scar.metrics import scar_metrics
    from somv2v.scar.train import batched_outputs, load_checkpoint
    from somv2v.world.dataset import is_multiscene, scene_names

    torch.set_num_threads(args.threads)
    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out validation scenes)")
    held = scene_names(root, "val")
    model, ck = load_checkpoint(Path(args.checkpoint))
    if model.config.head != "occ-count":
        raise SystemExit(f"{args.checkpoint}: head {model.config.head}, not occ-count")
    layers = list(model.config.layers)
    cuts = [float(c) for c in args.cuts.split(",")]
    per_vtd = {}
    for vtd in args.vtd.split(","):
        # the shards hold no points: a layer that needs them gets the LiDAR regenerated
        va, pts = scene_split(root, vtd, "val", held, points=any(x in POINT_LAYERS for x in layers))
        both = batched_outputs(model, va, layers, lambda out: torch.stack([torch.sigmoid(out[:, 0]), out[:, 1]], 1).numpy(),
                               points=pts)
        per_vtd[vtd] = (va, both[:, 0], both[:, 1])
    rows = []
    for c in cuts:
        row = {"cut": c, "vtd": {}}
        tot = {"fa_num": 0.0, "fa_den": 0.0}
        for vtd, (va, p, n) in per_vtd.items():
            area = label_cell_area(va["boxes"], p.shape[-1])[:, None, None]
            pred = n * (p >= c) / area
            m = scar_metrics(pred, va["labels"], va["boxes"])
            row["vtd"][vtd] = {k: m[k] for k in ("p_reg", "p_cla", "recall", "false_alarm", "samples")}
            zeros = (np.rint(va["labels"] * area) < 1).sum()
            tot["fa_num"] += m["false_alarm"] * zeros
            tot["fa_den"] += zeros
        row["false_alarm"] = tot["fa_num"] / max(tot["fa_den"], 1)
        row["p_reg"] = float(np.mean([v["p_reg"] for v in row["vtd"].values()]))
        rows.append(row)
        print(f"cut {c:.2f}: " + "  ".join(
            f"{v}: P_reg {100 * m['p_reg']:.1f} rec {100 * m['recall']:.1f} FA {100 * m['false_alarm']:.2f} "
            f"P_cla {100 * m['p_cla']:.2f}" for v, m in row["vtd"].items()), flush=True)
    picks = {}
    for fa in (float(x) for x in args.max_fa.split(",")):
        ok = [r for r in rows if r["false_alarm"] <= fa]
        best = max(ok, key=lambda r: r["p_reg"]) if ok else None
        picks[str(fa)] = None if best is None else best["cut"]
        print(f"max FA {100 * fa:.1f} %: " + ("no cut" if best is None else
              f"cut {best['cut']:.2f} (mean P_reg {100 * best['p_reg']:.1f} %, FA {100 * best['false_alarm']:.2f} %)"))
    if args.json:
        Path(args.json).write_text(json.dumps({"checkpoint": args.checkpoint, "held_out_val_scenes": held,
                                               "rows": rows, "picks": picks}, indent=1))


if __name__ == "__main__":
    main()
