"""The ``sbr_image`` layer's launch and refinement settings, one at a time, on held-out validation links (issue 10)

    .venv/bin/python benchmarks/sbr_image_sweep.py --data DATA [--vtd high,low] [--samples 300] \
        [--json docs/scar/diagnostics/sbr_image_sweep.json]

Why: at the 1 % false-alarm cut the shipped network and a per-cell combiner of every layer do no better
than ``sbr_image`` alone (``benchmarks/cell_combiner.py``), so the layer is what limits recall there. Each
row changes one of ``somv2v.scar.raylaunch``'s settings from its value (the compiled kernels take them
as arguments, so nothing is recompiled) and scores the layer alone on the same random held-out
validation links (seed 0, the LiDAR regenerated), pooled to the label grid by the sum, as
``benchmarks/layer_roc.py``: ROC AUC and recall at 1 % false alarms, and the time a link. The test
scenes are not read.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROWS = [("as shipped", {}),
        ("SBR_RAYS 2880", {"SBR_RAYS": 2880}),
        ("SBR_RAYS 720", {"SBR_RAYS": 720}),
        ("IMAGE_RECEPTION_M 20", {"IMAGE_RECEPTION_M": 20.0}),
        ("IMAGE_RECEPTION_M 5", {"IMAGE_RECEPTION_M": 5.0}),
        ("IMAGE_ANGLE_SIN 20 deg", {"IMAGE_ANGLE_SIN": math.sin(math.radians(20.0))}),
        ("IMAGE_ANGLE_SIN 5 deg", {"IMAGE_ANGLE_SIN": math.sin(math.radians(5.0))}),
        ("IMAGE_LINE_CELLS 1.0", {"IMAGE_LINE_CELLS": 1.0}),
        ("IMAGE_LINE_CELLS 0.25", {"IMAGE_LINE_CELLS": 0.25}),
        ("SBR_HEIGHT_FRACTION 0.7", {"SBR_HEIGHT_FRACTION": 0.7}),
        ("SBR_SOURCE_CLEAR_M 1.0", {"SBR_SOURCE_CLEAR_M": 1.0})]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high,low")
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--json")
    args = ap.parse_args()
    from tqdm import tqdm

    from scar_roc import roc_row, roc_text, scene_split
    from somv2v.scar import raylaunch, specular
    from somv2v.scar.features import FeatureConfig, extra_layers
    from somv2v.scar.metrics import predicted_counts
    from somv2v.world.dataset import is_multiscene, scene_names

    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    g, s = FeatureConfig().grid, FeatureConfig().label_grid
    specular.warm_up()
    raylaunch.warm_up()
    shipped = {k: getattr(raylaunch, k) for _, ch in ROWS for k in ch}
    res = {"samples": args.samples, "rows": {}}
    for vtd in args.vtd.split(","):
        d, store = scene_split(root, vtd, "val", scene_names(root, "val"), args.samples, points=True)
        pts = [store.valid(i) for i in range(len(d["labels"]))]
        pos = (predicted_counts(d["labels"], d["boxes"]) >= 1).reshape(-1)
        jitter = 1e-9 * np.random.default_rng(0).random(len(pos))
        print(f"{vtd} VTD: {len(pos) // (s * s)} held-out validation links, {100 * pos.mean():.2f} % non-zero cells")
        for name, change in tqdm(ROWS, desc=vtd, leave=False):
            for k, v in change.items():
                setattr(raylaunch, k, v)
            try:
                t0, score = time.perf_counter(), []
                for i in range(len(d["labels"])):
                    m = extra_layers(d["features"][i][0].astype(np.float32), d["boxes"][i], d["tx_pos"][i],
                                     d["rx_pos"][i], ("sbr_image",), pts[i])[0].astype(np.float64)
                    score.append(m.reshape(s, g // s, s, g // s).sum((1, 3)).ravel())
                ms = 1e3 * (time.perf_counter() - t0) / len(d["labels"])
            finally:
                for k in change:
                    setattr(raylaunch, k, shipped[k])
            r = roc_row(np.concatenate(score) + jitter, pos)
            r["ms_per_link"] = ms
            res["rows"].setdefault(name, {})[vtd] = r
            tqdm.write(f"  {name:<26} {roc_text(r)}  ({ms:.2f} ms a link)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
