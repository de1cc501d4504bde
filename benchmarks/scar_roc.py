"""Recall of the non-zero cells at a fixed false-alarm rate, on the held-out scenes (issue 10).

    .venv/bin/python benchmarks/scar_roc.py --checkpoint runs/X/best.pt --data DATA \
        --json docs/scar/ablation/ROW_roc.json [--splits val,test] [--fa 0.005,0.01,0.02]

Why: the paper's P_reg sums only over label non-zero cells, so it does not see false alarms,
and a model that predicts more cells (a lower occupancy cut, a smeared regression) scores a
higher P_reg at a worse P_cla. Rows of an ablation that sit at different false-alarm rates
cannot be ranked by P_reg. This script ranks them by their scores instead: per cell, the
predicted count (single-map heads) or the occupancy probability (``occ-count``), and reports,
per VTD and split, the recall of the label non-zero cells (round(xi * area) >= 1) at the cut
where the false-alarm rate among label-zero cells is at most each ``--fa``, and the area under
the ROC curve; for the ``occ-count`` head also the one occupancy cut that keeps every VTD at or under
each rate (``somv2v export --occ-threshold`` takes it). Held-out scenes only: a multi-scene dataset's scenes whose role is not train
(the validation scenes for ``val``, the test scenes for ``test``).

Several ``--checkpoint``s score their ensemble: the mean of their occupancy probabilities per cell
(``occ-count`` heads only). That measures what averaging seeds would buy before paying for it in
the live node (each member costs one more inference per link).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def recall_at_fa(score: np.ndarray, pos: np.ndarray, fas) -> dict:
    """Recall of ``pos`` cells whose score is above the cut that keeps the false alarms <= fa."""
    neg = np.sort(score[~pos])[::-1]
    sp = score[pos]
    out = {}
    for fa in fas:
        k = int(np.floor(fa * len(neg)))  # at most k negatives may lie above the cut
        cut = neg[k] if k < len(neg) else -np.inf
        out[f"{fa:g}"] = {"recall": float((sp > cut).mean()) if len(sp) else float("nan"),
                          "false_alarm": float((neg > cut).mean()) if len(neg) else float("nan"), "cut": float(cut)}
    return out


def auc(score: np.ndarray, pos: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney, ties counted half)."""
    from scipy.stats import rankdata
    r = rankdata(score)
    n1, n0 = int(pos.sum()), int((~pos).sum())
    if not n1 or not n0:
        return float("nan")
    return float((r[pos].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def roc_row(score: np.ndarray, pos: np.ndarray) -> dict:
    """AUC and the recall at 1 % and 5 % false alarms of one set of per-cell scores."""
    at = recall_at_fa(score, pos, [0.01, 0.05])
    return {"auc": auc(score, pos), "recall_at_fa_1pct": at["0.01"]["recall"], "recall_at_fa_5pct": at["0.05"]["recall"]}


def roc_text(r: dict) -> str:
    """One ``roc_row`` as the benchmarks print it."""
    return (f"AUC {r['auc']:.3f}  recall@FA1% {100 * r['recall_at_fa_1pct']:5.1f}  "
            f"recall@FA5% {100 * r['recall_at_fa_5pct']:5.1f}")


def scene_split(root: Path, vtd: str, split: str, scenes, samples: int | None = None, points: bool = False):
    """(samples of ``split`` from ``scenes`` for one VTD, their PointStore or None): all of them, or a
    random ``samples`` (seed 0); the LiDAR regenerated when ``points`` (the shards hold none)."""
    from somv2v.scar.augment import PointStore
    from somv2v.scar.data import ARRAYS, load_split, select
    d = load_split(root, [vtd], split, keys=ARRAYS)
    d = select(d, np.isin(d["scene"], list(scenes)))
    if samples is not None:
        rng = np.random.default_rng(0)
        d = select(d, np.sort(rng.choice(len(d["labels"]), min(samples, len(d["labels"])), replace=False)))
    return d, (PointStore.build(root, [vtd], d) if points else None)


def cell_scores(model, d: dict, points=None) -> np.ndarray:
    """Per-cell scores [N, s, s] of a checkpoint's model: the occupancy probability (occ-count head) or
    the predicted count per label cell (single-map heads, ``count`` target)."""
    from somv2v.scar.train import batched_outputs, occupancy_probability
    layers = list(model.config.layers)
    if model.config.head == "occ-count":
        return occupancy_probability(model, d, points)
    return batched_outputs(model, d, layers, lambda out: model.predict_from(out).numpy().astype(np.float64),
                           points=points)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, action="append",
                    help="a checkpoint; several: their ensemble (mean occupancy probability)")
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high,medium,low")
    ap.add_argument("--splits", default="val,test")
    ap.add_argument("--fa", default="0.005,0.01,0.02")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", required=True)
    args = ap.parse_args()

    import torch

    from somv2v.scar.features import POINT_LAYERS, label_cell_area
    from somv2v.scar.train import load_checkpoint
    from somv2v.world.dataset import is_multiscene, read_scenes

    torch.set_num_threads(args.threads)
    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    held = [sc["name"] for sc in read_scenes(root) if sc["role"] != "train"]
    members = [load_checkpoint(Path(c)) for c in args.checkpoint]
    model, ck = members[0]
    layers, head = list(model.config.layers), model.config.head
    if len(members) > 1 and any(m.config.head != "occ-count" for m, _ in members):
        raise SystemExit("scar_roc: an ensemble needs occ-count checkpoints (it averages occupancy probabilities)")
    fas = [float(x) for x in args.fa.split(",")]
    one = len(members) == 1
    res = {"checkpoint": args.checkpoint[0] if one else args.checkpoint,
           "epoch": ck["epoch"] if one else [c["epoch"] for _, c in members], "head": head, "layers": layers,
           "score": "occupancy probability" if head == "occ-count" else "predicted count", "splits": {}}
    need_points = any(x in POINT_LAYERS for m, _ in members for x in m.config.layers)
    for split in args.splits.split(","):
        res["splits"][split] = {}
        for vtd in args.vtd.split(","):
            d, pts = scene_split(root, vtd, split, held, points=need_points)
            tc = ck["train_config"].get("target", "density")
            s = np.mean([cell_scores(m, d, pts) for m, _ in members], axis=0)
            if head != "occ-count" and tc != "count":  # a density model: its count per cell
                s = s * label_cell_area(d["boxes"], s.shape[-1])[:, None, None]
            s = s.ravel()
            area = label_cell_area(d["boxes"], d["labels"].shape[-1])[:, None, None]
            pos = (np.rint(d["labels"] * area) >= 1).ravel()
            res["splits"][split][vtd] = {"at_fa": recall_at_fa(s, pos, fas), "auc": auc(s, pos),
                                         "samples": int(len(d["labels"])), "positives": int(pos.sum())}
            r1 = res["splits"][split][vtd]["at_fa"]
            print(f"{split} {vtd}: AUC {res['splits'][split][vtd]['auc']:.3f}  " + "  ".join(
                f"recall@FA{100 * float(k):g}% {100 * v['recall']:.1f}" for k, v in r1.items()), flush=True)
        if head == "occ-count":
            # the occupancy cut that keeps each VTD's false alarms at or under each rate: what
            # `somv2v export --occ-threshold` takes when the cut is chosen on the validation split
            per = [res["splits"][split][v]["at_fa"] for v in args.vtd.split(",")]
            cuts = {k: float(np.nextafter(np.float32(max(p[k]["cut"] for p in per)), np.float32(1)))
                    for k in per[0]}
            res["splits"][split + "_occ_cut"] = cuts
            print(f"{split}: occupancy cut for every VTD's false alarms <= " + ", ".join(
                f"{100 * float(k):g}%: {c:.6f}" for k, c in cuts.items()))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
