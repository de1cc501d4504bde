"""Where an occ-count model's P_reg goes: missed cells against count errors (issue 10).

    .venv/bin/python benchmarks/scar_preg_budget.py --data DATA [--model M.onnx] [--split val] \
        [--samples 600] --json docs/scar/diagnostics/preg_budget.json
    .venv/bin/python benchmarks/scar_preg_budget.py --plot default=A.json l1d=B.json --figure F.png

Why: P_reg = 1 - sum |d_p - d_g| / sum d_g over the label's non-zero cells (densities, so a short
link's cell weighs up to ~400x a long one's). A cell the model calls zero loses all of its d_g; a
cell it finds loses |d_p - d_g|. Which of the two dominates decides whether the occupancy (the
ranking, the cut) or the count head is the lever. Per VTD, on the held-out scenes of ``--split``
(scenes never trained on; ``val`` unless you mean to read the test scenes), at the model's own cut:

- ``p_reg``: as ``somv2v evaluate`` reports it (``p_reg_moving``: the moving links alone);
- ``lost_missed``, ``lost_count``: the two shares of sum d_g that P_reg loses;
- ``recall``, ``recall_density``: the share of the non-zero cells found, and of their density;
- what P_reg would be with the found cells' counts exact (``p_reg_exact_counts`` = 1 - lost_missed),
  rounded to whole scatterers (``p_reg_round``: the channel model places round(xi * area)), or all
  1 (``p_reg_count1``), and with every cell found (the count head alone, ``p_reg_all_found``);
- ``short_link_share``: the share of sum d_g held by the quarter of links with the smallest cells;
- with ``--round-at TAU ...``: ``p_reg_round_at``, P_reg with each found cell's count rounded up from the
  fractional part TAU (floor(raw + 1 - TAU); 0.5 is ``p_reg_round`` but for exact halves);
- the label's counts in the non-zero cells and the model's mean count for each.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np


def budget(pred: np.ndarray, raw: np.ndarray, label: np.ndarray, area: np.ndarray, round_at=()) -> dict:
    """The P_reg budget from densities at the cut (``pred``), counts without the cut (``raw``), the
    label's densities and each sample's label cell area [N]; with ``round_at`` (fractional parts tau),
    ``p_reg_round_at``: P_reg with each found cell's count rounded up from tau, floor(raw + 1 - tau)."""
    a = area[:, None, None]
    gc = np.rint(label * a)
    gn = gc >= 1
    hit = gn & (np.rint(pred * a) >= 1)
    miss = gn & ~hit
    total = label[gn].sum()

    def p_reg_with(dens):  # found cells take ``dens``, missed ones stay at the model's (zero) output
        d = np.where(hit, dens, pred)
        return float(1 - np.abs(d - label)[gn].sum() / total)

    lost_missed = float(np.abs(pred - label)[miss].sum() / total)
    lost_count = float(np.abs(pred - label)[hit].sum() / total)
    per_link = np.where(gn, label, 0).sum((1, 2))
    small = area <= np.quantile(area, 0.25)
    bins = {"1": (gc == 1), "2": (gc == 2), "3-4": (gc >= 3) & (gc <= 4), "5-8": (gc >= 5) & (gc <= 8), ">8": gc > 8}
    counts = {k: {"cells": float((m & gn).sum() / gn.sum()), "density_share": float(label[m & gn].sum() / total),
                  "mean_count_found": float(raw[m & hit].mean()) if (m & hit).any() else float("nan"),
                  "recall": float((m & hit).sum() / max((m & gn).sum(), 1))} for k, m in bins.items()}
    return {
        "p_reg": 1 - lost_missed - lost_count,  # the label's non-zero cells are the missed and the found ones
        "lost_missed": lost_missed, "lost_count": lost_count,
        "recall": float(hit.sum() / gn.sum()), "recall_density": float(label[hit].sum() / total),
        "p_reg_exact_counts": 1 - lost_missed,
        "p_reg_round": p_reg_with(np.rint(raw) / a),
        "p_reg_count1": p_reg_with(1.0 / np.broadcast_to(a, label.shape)),
        "p_reg_all_found": float(1 - np.abs(raw / a - label)[gn].sum() / total),
        "short_link_share": float(per_link[small].sum() / per_link.sum()),
        "label_counts": counts, "cells": int(gn.sum()), "samples": int(len(label)),
        **({"p_reg_round_at": {f"{t:.2f}": p_reg_with(np.floor(raw + 1 - t) / a) for t in round_at}}
           if round_at else {}),
    }


def plot(budgets: dict, out: Path, title: str = "") -> None:
    """Stacked bars per VTD and model: P_reg, the share lost to missed cells, the share lost to counts."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    vtds = list(next(iter(budgets.values()))["vtd"])
    fig, ax = plt.subplots(figsize=(2.2 + 1.6 * len(vtds) * len(budgets) / 2, 4.2))
    w = 0.8 / len(budgets)
    for k, (name, res) in enumerate(budgets.items()):
        x = np.arange(len(vtds)) + (k - (len(budgets) - 1) / 2) * w
        kept = np.array([100 * res["vtd"][v]["p_reg"] for v in vtds])
        cnt = np.array([100 * res["vtd"][v]["lost_count"] for v in vtds])
        miss = np.array([100 * res["vtd"][v]["lost_missed"] for v in vtds])
        ax.bar(x, kept, w, color="tab:green", edgecolor="k", label="P_reg" if k == 0 else None)
        ax.bar(x, cnt, w, bottom=kept, color="tab:orange", edgecolor="k", label="lost: counts of found cells" if k == 0 else None)
        ax.bar(x, miss, w, bottom=kept + cnt, color="tab:red", edgecolor="k", label="lost: missed cells" if k == 0 else None)
        for xi, v in zip(x, kept):
            ax.text(xi, v / 2, f"{v:.1f}", ha="center", va="center", fontsize=7, rotation=90)
            ax.text(xi, 101, name, ha="center", va="bottom", fontsize=6, rotation=90)
    ax.set_xticks(np.arange(len(vtds)), [f"{v} VTD" for v in vtds])
    ax.set_ylabel("% of the label's density")
    ax.set_title(title, fontsize=9)
    ax.set_ylim(0, 100 + 3 * max(len(n) for n in budgets))
    ax.set_yticks(range(0, 101, 20))
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plot", nargs="+", metavar="NAME=JSON", help="draw budgets written before into --figure; no model run")
    ap.add_argument("--figure", help="with --plot: the PNG to write")
    ap.add_argument("--title", default="", help="with --plot: the figure's title")
    ap.add_argument("--model", default=None, help="an exported occ-count model (default: the shipped one)")
    ap.add_argument("--data")
    ap.add_argument("--vtd", default="high,medium,low")
    ap.add_argument("--split", default="val")
    ap.add_argument("--samples", type=int, default=None, help="a random subset of links per VTD (seed 0)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--round-at", type=float, nargs="+", default=None, metavar="TAU",
                    help="also P_reg with each found cell's count rounded up from the fractional part TAU")
    ap.add_argument("--json")
    args = ap.parse_args()
    if args.plot:
        if not args.figure or any("=" not in a for a in args.plot):
            raise SystemExit("--plot NAME=JSON ... needs --figure PNG")
        plot({a.split("=", 1)[0]: json.loads(Path(a.split("=", 1)[1]).read_text()) for a in args.plot}, Path(args.figure),
             args.title)
        return
    if not args.data or not args.json:
        raise SystemExit("--data and --json are needed (or --plot ... --figure)")

    from scar_roc import scene_split  # this script's folder is on sys.path
    from somv2v.scar.data import static_links
    from somv2v.scar.evaluate import model_inputs
    from somv2v.scar.features import label_cell_area
    from somv2v.scar.infer import DEFAULT_MODEL, ScarModel
    from somv2v.scar.recut import set_occ_threshold
    from somv2v.world.dataset import is_multiscene, read_scenes

    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    held = [sc["name"] for sc in read_scenes(root) if sc["role"] != "train"]
    path = Path(args.model) if args.model else DEFAULT_MODEL
    model = ScarModel.load(path, threads=args.threads)
    if model.metadata.get("head") != "occ-count":
        raise SystemExit(f"{path}: not an occ-count model")
    with tempfile.TemporaryDirectory() as tmp:  # the same weights with no cut: every cell's count
        from somv2v.scar.round_counts import is_rounded, strip_round_counts
        src = path
        if is_rounded(model.metadata):   # the head's raw counts, not the shipped model's whole ones
            src = strip_round_counts(path, Path(tmp) / "unrounded.onnx")
        uncut = ScarModel.load(set_occ_threshold(src, Path(tmp) / "uncut.onnx", 1e-9), threads=args.threads)
    res = {"model": str(path), "split": args.split, "scenes": held, "vtd": {}}
    for vtd in args.vtd.split(","):
        d, _ = scene_split(root, vtd, args.split, held, samples=args.samples)
        x = model_inputs(model, root, vtd, d)
        area = label_cell_area(d["boxes"], d["labels"].shape[-1])
        pred = model.predict_batched(x, d["boxes"]).astype(np.float64)
        raw = uncut.predict_batched(x, d["boxes"]).astype(np.float64) * area[:, None, None]  # counts
        r = res["vtd"][vtd] = budget(pred, raw, d["labels"].astype(np.float64), area, args.round_at or ())
        mv = ~static_links(d)
        if args.round_at:
            print(f"{args.split} {vtd}: P_reg with counts rounded up from tau: " +
                  ", ".join(f"{k} {100 * v:.2f}" for k, v in r["p_reg_round_at"].items()), flush=True)
        r["p_reg_moving"] = budget(pred[mv], raw[mv], d["labels"][mv].astype(np.float64),
                                   area[mv])["p_reg"] if mv.any() else float("nan")
        print(f"{args.split} {vtd} ({r['samples']} links, {r['cells']} non-zero cells): P_reg {100 * r['p_reg']:.1f} % = "
              f"100 - {100 * r['lost_missed']:.1f} (missed) - {100 * r['lost_count']:.1f} (counts of found cells); "
              f"recall {100 * r['recall']:.1f} % of cells, {100 * r['recall_density']:.1f} % of density; "
              f"exact counts {100 * r['p_reg_exact_counts']:.1f}, rounded {100 * r['p_reg_round']:.1f}, "
              f"all 1 {100 * r['p_reg_count1']:.1f}, every cell found {100 * r['p_reg_all_found']:.1f}; "
              f"smallest-cell quarter of links holds {100 * r['short_link_share']:.1f} % of the density; "
              f"P_reg of the moving links {100 * r['p_reg_moving']:.1f} %", flush=True)
        for k, c in r["label_counts"].items():
            print(f"    label count {k:>4}: {100 * c['cells']:5.1f} % of cells, {100 * c['density_share']:5.1f} % of "
                  f"density, recall {100 * c['recall']:5.1f} %, mean predicted count where found {c['mean_count_found']:.2f}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
