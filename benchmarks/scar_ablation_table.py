"""The issue-10 ablation table and figure, from the evaluation JSONs of `scripts/scar_ablation.sh`.

    .venv/bin/python benchmarks/scar_ablation_table.py [--dir docs/scar/ablation]
        [--md docs/scar/ablation/ablation.md] [--png docs/figures/scar/ablation.png]
        [--readme docs/scar/README.md]   # also replace the block between the ablation markers there

Every row of DIR (ROW_row.json, ROW_val.json, ROW_test.json) changes one thing against the
reference row ``r0-ref`` (run A's recipe at the reduced budget of DIR/budget.json). The figures
are those of the **held-out layouts** (scenes no model was trained on): the validation scenes,
where a choice may be made, and the test scenes, reported only. ``r0-seed1`` (the reference with
another seed), when present, gives the seed-to-seed spread that a difference has to beat.

The paper's P_reg sums over label non-zero cells only, so it does not see false alarms: a row
that predicts more cells gains P_reg and loses P_cla (the occ-count cuts below show it). Rows
are therefore also ranked by the recall of non-zero cells at 1 % false alarms (the issue's
operating point), from ROW_roc.json (``benchmarks/scar_roc.py``: the model's per-cell scores,
so it does not depend on where a row's own cut sits). The
full-budget runs A (shipped) and B (every option at once, docs/scar/multiscene) are added below
the line for scale; they are not at the ablation's budget.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

VTDS = ("high", "medium", "low")
BEGIN, END = "<!-- ablation table: benchmarks/scar_ablation_table.py -->", "<!-- end of ablation table -->"
REF = "r0-ref"
# row -> what it changes (the order of the table)
ROWS = {
    "r0-ref": "reference: run A's recipe (w8-d10, count target, flips, select on val loss)",
    "r0-seed1": "reference, seed 1 (seed-to-seed spread)",
    "r1-data": "data: --reverse max --frozen-stride 5 (frozen stride inactive: the bug fixed since; half the steps)",
    "r1-data-steps": "data: --reverse max --frozen-stride 5 (fixed), 7 epochs = r0's optimizer steps",
    "r2-layers": "inputs: --layers antennas,excess,occupancy,cell_size",
    "r2-layers-seed1": "inputs: as r2-layers, seed 1 (compare with r0-seed1)",
    "r2-antennas": "inputs: --layers antennas",
    "r2-excess": "inputs: --layers excess",
    "r3-occ-count": "head+loss: --head occ-count (focal + Poisson)",
    "r3-occ-count-t0.3": "head+loss: occ-count, exported with --occ-threshold 0.3 (P_reg rises with FA)",
    "r3-occ-count-t0.2": "head+loss: occ-count, exported with --occ-threshold 0.2 (P_reg rises with FA)",
    "r3-occ-count-t0.1": "head+loss: occ-count, exported with --occ-threshold 0.1 (P_reg rises with FA)",
    "r3-softplus-poisson": "head+loss: --head softplus --loss poisson",
    "r3-l1": "loss: --loss l1",
    "r6-point-aug": "augmentation: --point-aug prob=0.5,yaw_deg=180,box_jitter=0.1,dropout=0.3,noise_m=0.02",
    "r5-w4-d10": "capacity: --variant w4-d10 (4x the compute; 31 ms for 18 links: over the 15 ms budget)",
    "r7-mirror": "inputs: --layers mirror (LiDAR normals vs the Tx/Rx bisector)",
    "r7-mirror-seed1": "inputs: as r7-mirror, seed 1",
    "r8-occ-mirror": "head+inputs: --head occ-count --layers mirror,antennas,excess",
    "r9-occ-specular": "head+inputs: --head occ-count --layers specular,specular2,antennas,excess",
    "r9-specular": "inputs: --layers specular,specular2,antennas,excess",
    "r10-skip": "architecture: --variant w8-d10-skip (the encoder's 10 x 10 features join the head)",
    "r10-skip-seed1": "architecture: as r10-skip, seed 1 (compare with r0-seed1)",
    "r11-skip-occ-specular": "architecture+head+inputs: w8-d10-skip, occ-count, specular,specular2,antennas,excess",
    "r12-skip-specular": "architecture+inputs: w8-d10-skip, specular,specular2,antennas,excess (ReLU count head)",
    "r11-skip-occ-specular-seed1": "as r11-skip-occ-specular, seed 1",
    "r4-select-p_reg": "selection: --select p_reg (pooled validation split)",
    "r4-select-heldout_p_reg": "selection: --select heldout_p_reg (held-out val scenes)",
}
CONTEXT = {  # full-budget runs (8 epochs): scale, not ablation rows; (val, test, roc)
    "A (8 epochs, shipped until 2026-12-15)": ("docs/scar/multiscene/A-data-only_val_eval.json", "docs/scar/multiscene/A-data-only_test_eval.json",
                              "docs/scar/multiscene/A-data-only_roc.json"),
    "B (8 epochs, all options)": ("docs/scar/multiscene/B-options_val_eval.json",
                                  "docs/scar/multiscene/B-options_test_eval.json", "docs/scar/multiscene/B-options_roc.json"),
    "skip (8 epochs: A + --variant w8-d10-skip)": ("docs/scar/skip/skip-8_val.json", "docs/scar/skip/skip-8_test.json",
                                                 "docs/scar/skip/skip-8_roc.json"),
    "skip + specular (8 epochs: A + -skip + specular,specular2,antennas,excess)": (
        "docs/scar/skip/skip-spec-8_val.json", "docs/scar/skip/skip-spec-8_test.json", "docs/scar/skip/skip-spec-8_roc.json"),
    "skip + occ-count + specular (8 epochs, cut 0.45 for FA <= 2 % on held-out val)": (
        "docs/scar/skip/skip-occ-spec-8_val.json", "docs/scar/skip/skip-occ-spec-8_test.json",
        "docs/scar/skip/skip-occ-spec-8_roc.json"),
}


def held_out(res: dict) -> dict:
    """Per VTD: the held-out layouts' block (model, all-zero, subsets)."""
    out = {}
    for v in VTDS:
        r = res["vtd"][v]
        out[v] = (r.get("layouts") or {}).get("held-out") or r
    return out


def figures(res: dict) -> dict:
    h = held_out(res)
    f = {}
    for v in VTDS:
        m, z = h[v]["model"], h[v]["all-zero"]
        mov = (h[v].get("subsets") or {}).get("moving")
        f[v] = {"p_reg": m["p_reg"], "p_reg_moving": mov["model"]["p_reg"] if mov else float("nan"),
                "recall": m["recall"], "fa": m["false_alarm"], "p_cla": m["p_cla"], "p_cla_zero": z["p_cla"],
                "samples": m["samples"]}
    return f


def _hml(f, key, d=1):
    return " / ".join(f"{100 * f[v][key]:.{d}f}" for v in VTDS)


def _auc(f) -> str:
    """ROC AUC of the per-cell scores, h / m / l (threshold-free: rows at any false-alarm rate compare)."""
    return "-" if not np.isfinite(mean(f, "auc")) else " / ".join(f"{f[v]['auc']:.3f}" for v in VTDS)


def mean(f, key):
    return float(np.mean([f[v][key] for v in VTDS]))


def roc_figures(d: Path, name: str, meta: dict) -> dict | None:
    """{split: {vtd: recall at FA <= 1 %}} of a row, or of the checkpoint an export row re-cut."""
    p = d / f"{name}_roc.json"
    if not p.exists() and "--occ-threshold" in meta.get("options", "") and meta.get("from"):
        p = d / f"{Path(meta['from']).parent.name}_roc.json"  # same scores, another cut
    if not p.exists():
        return None
    r = json.loads(p.read_text())
    return {sp: {v: (r["splits"][sp][v]["at_fa"]["0.01"]["recall"], r["splits"][sp][v]["auc"]) for v in VTDS}
            for sp in r["splits"]}


def load_rows(d: Path) -> dict:
    rows = {}
    for name in list(ROWS) + sorted(p.name[:-9] for p in d.glob("*_row.json") if p.name[:-9] not in ROWS):
        v, t = d / f"{name}_val.json", d / f"{name}_test.json"
        if v.exists() and t.exists():
            meta = json.loads((d / f"{name}_row.json").read_text()) if (d / f"{name}_row.json").exists() else {}
            rows[name] = {"val": figures(json.loads(v.read_text())), "test": figures(json.loads(t.read_text())),
                          "meta": meta}
            roc = roc_figures(d, name, meta)
            for sp in ("val", "test"):
                for vtd in VTDS:
                    rows[name][sp][vtd]["recall_at_fa1"], rows[name][sp][vtd]["auc"] = (
                        roc[sp][vtd] if roc and sp in roc else (float("nan"), float("nan")))
    return rows


def table(rows: dict, split: str, ref: dict | None, spread: dict | None) -> list[str]:
    """``spread``: {metric: seed-to-seed difference of the reference's mean}, marks what lies within it."""
    out = ["| row | change | P_reg h / m / l | P_reg moving | Δ mean P_reg vs r0 | recall h / m / l | "
           "FA h / m / l | P_cla h / m / l (all-zero) | recall at FA 1 % | Δ mean vs r0 | ROC AUC h / m / l |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in rows.items():
        f = r[split]
        delta = "" if ref is None or name == REF else f"{100 * (mean(f, 'p_reg') - mean(ref[split], 'p_reg')):+.1f}"
        if delta and spread and abs(mean(f, 'p_reg') - mean(ref[split], 'p_reg')) <= spread["p_reg"]:
            delta += " (within seed spread)"
        r1 = "-" if not np.isfinite(mean(f, "recall_at_fa1")) else _hml(f, "recall_at_fa1")
        d1 = ""
        if ref is not None and name != REF and np.isfinite(mean(f, "recall_at_fa1")):
            dv = mean(f, 'recall_at_fa1') - mean(ref[split], 'recall_at_fa1')
            d1 = f"{100 * dv:+.1f}"
            if spread and np.isfinite(spread["recall_at_fa1"]) and abs(dv) <= spread["recall_at_fa1"]:
                d1 += " (within seed spread)"
        out.append(f"| {name} | {ROWS.get(name, r['meta'].get('options', ''))} | {_hml(f, 'p_reg')} | "
                   f"{_hml(f, 'p_reg_moving')} | {delta} | {_hml(f, 'recall')} | {_hml(f, 'fa')} | "
                   f"{_hml(f, 'p_cla')} ({_hml(f, 'p_cla_zero')}) | {r1} | {d1} | {_auc(f)} |")
    return out


def context_rows(root: Path) -> dict:
    out = {}
    for name, (v, t, roc) in CONTEXT.items():
        if (root / v).exists() and (root / t).exists():
            out[name] = {"val": figures(json.loads((root / v).read_text())),
                         "test": figures(json.loads((root / t).read_text())), "meta": {"options": name}}
            rf = roc_figures((root / roc).parent, (root / roc).name[:-9], {})
            for sp in ("val", "test"):
                for vtd in VTDS:
                    out[name][sp][vtd]["recall_at_fa1"], out[name][sp][vtd]["auc"] = (
                        rf[sp][vtd] if rf else (float("nan"), float("nan")))
    return out


def figure(rows: dict, ctx: dict, png: Path, budget: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(rows) + list(ctx)
    allr = {**rows, **ctx}
    fig, axes = plt.subplots(1, 4, figsize=(18, 0.42 * len(names) + 1.8), sharey=True)
    y = np.arange(len(names))
    panels = ((axes[0], "val", "p_reg", "held-out val: P_reg (%)"),
              (axes[1], "val", "recall_at_fa1", "held-out val: recall at FA 1 % (%)"),
              (axes[2], "test", "p_reg", "held-out test (report only): P_reg (%)"),
              (axes[3], "test", "recall_at_fa1", "held-out test: recall at FA 1 % (%)"))
    for ax, split, key, title in panels:
        for k, (v, mk) in enumerate(zip(VTDS, ("o", "s", "^"))):
            ax.scatter([100 * allr[n][split][v][key] for n in names], y + (k - 1) * 0.2, marker=mk, label=v)
        if REF in rows:
            ax.axvline(100 * mean(rows[REF][split], key), color="grey", lw=0.8, ls="--")
        ax.set_title(title, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
        ax.axhline(len(rows) - 0.5, color="k", lw=0.6)
    axes[0].set_yticks(y, names)
    axes[0].invert_yaxis()
    axes[3].legend(title="VTD", fontsize=8)
    fig.suptitle(f"ScaR ablation, one change per row, {budget.get('epochs', '?')} epochs at stride "
                 f"{budget.get('stride', '?')} (below the line: full-budget runs A and B, 8 epochs)", fontsize=10)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dir", default="docs/scar/ablation")
    ap.add_argument("--md", default=None, help="write the markdown here (default DIR/ablation.md)")
    ap.add_argument("--png", default="docs/figures/scar/ablation.png")
    ap.add_argument("--readme", default=None, help="replace the text between BEGIN and END markers in this file")
    args = ap.parse_args()
    d = Path(args.dir)
    rows = load_rows(d)
    if not rows:
        raise SystemExit(f"{d}: no row has both ROW_val.json and ROW_test.json")
    budget = json.loads((d / "budget.json").read_text()) if (d / "budget.json").exists() else {}
    ref = rows.get(REF)
    spread = {}
    for split in ("val", "test"):
        spread[split] = ({k: abs(mean(rows["r0-seed1"][split], k) - mean(ref[split], k))
                          for k in ("p_reg", "recall_at_fa1")} if ref and "r0-seed1" in rows else None)
    ctx = context_rows(Path("."))
    lines = [f"Budget of every row: `{budget.get('base', '?')}` on `{budget.get('data', '?')}`, plus the row's "
             "change. Figures in percent, held-out layouts only (scenes never trained on); recall and FA of "
             "the non-zero cells (round(xi * area) >= 1); Δ: mean over the three VTDs, in points.", ""]
    for split, title in (("val", "Held-out validation scenes (where a choice may be made)"),
                         ("test", "Held-out test scenes (reported only, never used to choose)")):
        s = spread[split]
        lines += [f"### {title}", ""]
        if s is not None:
            lines += [f"Seed-to-seed spread of the reference (r0-ref vs r0-seed1): {100 * s['p_reg']:.1f} points of "
                      f"mean P_reg, {100 * s['recall_at_fa1']:.1f} points of mean recall at FA 1 % (two seeds: a "
                      "rough scale, not a confidence interval).", ""]
        lines += table(rows, split, ref, s) + [""]
    if ctx:
        lines += ["Full-budget runs for scale (8 epochs, not the ablation budget):", ""]
        for split in ("val", "test"):
            lines += [f"{'held-out validation' if split == 'val' else 'held-out test'}:", ""]
            lines += table(ctx, split, None, None) + [""]
    md = Path(args.md) if args.md else d / "ablation.md"
    md.write_text("\n".join(lines))
    if args.readme:
        rd = Path(args.readme)
        text = rd.read_text()
        if BEGIN not in text or END not in text:
            raise SystemExit(f"{rd}: has no {BEGIN} ... {END} block")
        head, rest = text.split(BEGIN, 1)
        rd.write_text(head + BEGIN + "\n" + "\n".join(lines) + "\n" + END + rest.split(END, 1)[1])
    figure(rows, ctx, Path(args.png), budget)
    print("\n".join(lines))
    print(f"wrote {md} and {args.png}")


if __name__ == "__main__":
    main()
