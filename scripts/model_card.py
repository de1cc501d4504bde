"""Write the model card of a ScaR ONNX model from what was measured.

    .venv/bin/python scripts/model_card.py --model somv2v/data/scar_default.onnx \
        --eval somv2v/data/scar_default_eval.json --bench somv2v/data/scar_bench.json \
        --history runs/w8-d10/history.json --command "..." > somv2v/data/scar_default.md

Every figure in the card comes from those files; nothing is typed in by hand.
"""

import argparse
import json
from pathlib import Path

from somv2v.scar.figures import PAPER_P_REG
from somv2v.scar.round_counts import is_rounded


def _label(ev: dict) -> str:
    kinds = sorted({r.get("label_paths", "all") for r in ev["vtd"].values()})
    return ", ".join({"all": "strongest (any kind)"}.get(k, k) for k in kinds)


def _dataset(ev: dict, listed: list | None = None) -> str:
    """What the model was evaluated (and trained) on, from the evaluation's scenes; the scenario
    folders from the dataset's scenes.json (``listed``) when it is given."""
    scenes = sorted({sc for r in ev["vtd"].values() for sc in r.get("scenes", {})})
    if not scenes or scenes == [""]:
        return "somv2v's own crossroad"
    where = "`scenarios/reference/` + the crossroad"
    if listed:
        dirs = sorted({str(Path(sc["scenario"]).parent) for sc in listed if "scenario" in sc})
        where = " + ".join(f"`{d}/`" for d in dirs)
    return f"somv2v's multi-scene dataset ({where}; {len(scenes)} scenes in the test split)"


def _scene_kinds(ev: dict, roles: dict) -> list[str]:
    """The test split per scene kind (crossroad, T-junction, straight), held-out and seen scenes apart
    (``roles``: scene -> role, from the dataset's scenes.json)."""
    import re
    if not roles or not any(r.get("scenes") for r in ev["vtd"].values()):
        return []
    out = ["## Per scene kind", "",
           "The test split grouped by the scene's kind (its name without the seed suffix): held-out = the scene "
           "never trained or selected on, seen = the test blocks of the training scenes of that kind. Pooled "
           "over the scenes' samples.", "",
           "| VTD | kind | scenes | P_cla | all-zero P_cla | recall | false alarms | P_reg | samples |",
           "|---|---|---|---|---|---|---|---|---|"]
    for vtd, r in ev["vtd"].items():
        groups = {}
        for name, b in (r.get("scenes") or {}).items():
            kind = re.sub(r"_s\d+$", "", name)
            role = "seen" if roles.get(name) == "train" else "held-out"
            groups.setdefault((kind, role), []).append(b)
        for (kind, role), bs in sorted(groups.items()):
            n = sum(b["model"]["samples"] for b in bs)
            w = lambda key, who="model": sum(b[who][key] * b[who]["samples"] for b in bs) / max(n, 1)  # noqa: E731
            out.append(f"| {vtd} | {kind} | {role} ({len(bs)}) | {100 * w('p_cla'):.1f} % | {100 * w('p_cla', 'all-zero'):.1f} % | "
                       f"{100 * w('recall'):.1f} % | {100 * w('false_alarm'):.1f} % | {100 * w('p_reg'):.1f} % | {n} |")
    return out + ["", "P_reg pooled here is sample-weighted over the scenes' own P_reg, not recomputed over their cells.", ""]


def _layouts(ev: dict) -> list[str]:
    """Held-out layouts (never trained on) next to the seen ones, when the evaluation has them."""
    if not any(r.get("layouts") for r in ev["vtd"].values()):
        return []
    out = ["## Held-out layouts", "",
           "Test scenes the model was never trained or selected on, against the test blocks of the training scenes.", "",
           "| VTD | layouts | links | P_cla | all-zero P_cla | recall | false alarms | P_reg | samples |",
           "|---|---|---|---|---|---|---|---|---|"]
    for vtd, r in ev["vtd"].items():
        for name, block in (r.get("layouts") or {}).items():
            if block is None:
                continue
            for links, b in (("all", block), ("moving", block["subsets"].get("moving")),
                             ("static", block["subsets"].get("static"))):
                if b is None:
                    continue
                m, z = b["model"], b["all-zero"]
                out.append(f"| {vtd} | {name} | {links} | {100 * m['p_cla']:.1f} % | {100 * z['p_cla']:.1f} % | "
                           f"{100 * m['recall']:.1f} % | {100 * m['false_alarm']:.1f} % | {100 * m['p_reg']:.1f} % | "
                           f"{m['samples']} |")
    return out + [""]


def _verdict(ev: dict) -> list[str]:
    """The comparison with the paper and the baselines, computed from the evaluation."""
    lines = []
    for vtd, r in ev["vtd"].items():
        m, z, o = r["model"], r["all-zero"], r.get("lidar-occupancy")
        goal = PAPER_P_REG.get(vtd)
        base = f"LiDAR-occupancy baseline {100 * o['p_reg']:.1f} %" if o else "no LiDAR-occupancy baseline"
        lines.append(
            f"- {vtd}: P_cla {100 * m['p_cla']:.1f} % ({'meets' if m['p_cla'] >= 0.93 else 'misses'} 93 %; "
            f"all-zero {100 * z['p_cla']:.1f} %), P_reg {100 * m['p_reg']:.1f} % "
            + (f"({'meets' if m['p_reg'] >= goal else 'misses'} the paper's {100 * goal:.0f} %; " if goal else "(")
            + f"{base})")
    return lines + [""]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--eval", required=True)
    ap.add_argument("--bench", required=True)
    ap.add_argument("--history", required=True)
    ap.add_argument("--command", action="append", default=[], help="a command that reproduces it (in order)")
    ap.add_argument("--scenes", help="the dataset's scenes.json (scene roles), for the per-kind table")
    ap.add_argument("--intro", help="a paragraph on why this model is the default (its figures cite their files)")
    ap.add_argument("--extra-eval", action="append", default=[], help="LABEL=eval.json of another model")
    ap.add_argument("--title", help="the card's heading (default: ScaR default model: `FILE`)")
    ap.add_argument("--role", help="the sentence after the heading (default: the network the live scar node runs "
                    "by default)")
    args = ap.parse_args()

    from somv2v.scar.infer import ScarModel

    m = ScarModel.load(args.model)
    meta = m.metadata
    ev = json.loads(Path(args.eval).read_text())
    listed = json.loads(Path(args.scenes).read_text())["scenes"] if args.scenes else None
    bench = json.loads(Path(args.bench).read_text())
    hist = json.loads(Path(args.history).read_text())
    tc = meta.get("train_config", {})
    cfg = meta.get("config", {})
    name = cfg.get("name", "?")
    size = Path(args.model).stat().st_size / 2**20
    out = [f"# {args.title or f'ScaR default model: `{Path(args.model).name}`'}", ""]
    out += [args.role or ("The SegNet scatterer-recognition network the live `scar` node runs by default "
                          "(paper Sec. III-B; `somv2v/scar/segnet.py`)."), ""]
    if args.intro:
        out += [args.intro, ""]
    out += ["## Configuration", "",
            f"- variant `{name}`: width divider {cfg.get('width_div')}, decoder stages {cfg.get('decoder_stages')} "
            f"of 5{', skip connection at the label grid' if cfg.get('skip') else ''}, input "
            f"[B, {cfg.get('in_channels', 3)}, 80, 80] raw ScaR features (the paper's 3"
            f"{''.join(' + ' + x for x in cfg.get('layers', []))}), output [B, 10, 10] "
            + ("scatterers per label cell" + (", rounded to whole scatterers (`somv2v export MODEL.onnx --out MODEL.onnx "
                                              "--round-counts`)" if is_rounded(meta) else "")
               + " (`ScarModel.predict` divides by each link's cell area: densities, 1/m^2)"
               if meta.get("target") == "count" else "scatterer density (1/m^2)"),
            f"- ONNX (opset 18, dynamo exporter), {size:.2f} MiB"]
    if cfg.get("head") == "occ-count":
        cut = meta.get("occ_threshold_set")
        out += [f"- occupancy cut: a cell is non-zero when its occupancy probability is >= {cfg.get('occ_threshold'):.4f}"
                + (f" (set after training, from {cut['from']:g}: {cut['why']}; `somv2v export MODEL.onnx "
                   f"--occ-threshold`)" if cut else " (the trained one)")]
    out += [""]
    out += ["## Data and training", "",
            f"- dataset: {_dataset(ev, listed)} ({', '.join(tc.get('vtds', []))} VTDs together), train split; "
            f"stride {tc.get('stride')} over training snapshots; {meta.get('samples', {}).get('train', '?')} "
            f"training and {meta.get('samples', {}).get('val', '?')} validation samples",
            f"- schedule: batch {tc.get('batch')}, Adam, lr {tc.get('lr')} halved at epochs "
            f"{tc.get('milestones') or [max(1, round(0.4 * tc['epochs'])), max(1, round(0.8 * tc['epochs']))]} "
            f"of {tc.get('epochs')} "
            f"(Table III's 40/80 of 100 scaled to the CPU budget), "
            + ("MSE on the scatterer count per label cell" if tc.get("target") == "count"
               else f"MSE on the density x {tc.get('loss_scale')}")
            + (", random flips/transposes of maps and label" if tc.get("augment") else "")
            + (f", head {tc['head']} (loss {tc.get('loss')}, occupancy {tc.get('occ_loss')}, counts "
               f"{tc.get('count_loss')})" if tc.get("head", "relu") != "relu" else "")
            + "".join(f", {what} of the positive cells weighted by 1 / cell area (capped: `train.DENSITY_WEIGHT_MAX`)"
                      for key, what in (("occ_weight", "occupancy loss"), ("count_weight", "count loss"))
                      if tc.get(key, "cells") == "density")
            + (f", extra input layers {'+'.join(tc['layers'])}" if tc.get("layers") else "")
            + (f", reverse-link twins: {tc['reverse']}" if tc.get("reverse", "keep") != "keep" else "")
            + (f", point augmentation {tc['point_aug']}" if tc.get("point_aug") else "")
            + (f", distilled from the mean occupancy of {len(tc['teachers'])} teacher(s) "
               f"(`{'`, `'.join(tc['teachers'])}`, soft-target weight {tc['distill']:g})" if tc.get("teachers") else "")
            + f", seed {tc.get('seed')}",
            f"- label: scatterers from the ray-traced **{_label(ev)}** paths within 40 dB of the strongest "
            f"(`somv2v/world/scatterers.py`)",
            f"- shipped checkpoint: the best on the validation split, after epoch {meta.get('epochs_done')} of "
            f"{len(hist)} run (validation loss {meta.get('best_val_loss'):.5f}; selected on "
            f"{meta.get('select', 'loss')})",
            f"- training time: {sum(h['seconds'] for h in hist) / 60:.0f} min on the CPU of the project machine "
            f"(2 cores, shared with other jobs)", ""]
    out += ["## Accuracy on the held-out test split", "",
            "P_cla and its breakdown (fractions of all cells), P_reg over the cells with scatterers (the paper's), "
            "P_reg_all over every cell. A cell is predicted non-zero when round(xi * cell area) >= 1.", "",
            "| VTD | predictor | P_cla | 0_0 | nz_nz | nz_0 | 0_nz | P_reg | P_reg_all | samples |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    rows = [("this model", ev)] + [tuple(x.split("=", 1)) for x in args.extra_eval]
    rows = [(lab, e if isinstance(e, dict) else json.loads(Path(e).read_text())) for lab, e in rows]
    for vtd in ev["vtd"]:
        for lab, e in rows:
            if vtd not in e["vtd"]:
                continue
            preds = [("model", lab)] + ([("lidar-occupancy", "baseline: LiDAR occupancy"),
                                         ("all-zero", "baseline: all zero")] if e is ev else [])
            for key, shown in preds:
                r = e["vtd"][vtd].get(key)
                if r is None:  # no occupancy density (test-only data, old model)
                    continue
                b = r["breakdown"]
                out.append(f"| {vtd} | {shown} | {100 * r['p_cla']:.1f} % | {100 * b['0_0']:.1f} | {100 * b['nz_nz']:.1f} | "
                           f"{100 * b['nz_0']:.1f} | {100 * b['0_nz']:.1f} | {100 * r['p_reg']:.1f} % | "
                           f"{100 * r['p_reg_all']:.1f} % | {r['samples']} |")
    out += ["", "Paper (Han et al.): P_cla > 93 % on every VTD; P_reg 85 / 88 / 89 % (high / medium / low).",
            ""] + _verdict(ev) + [
            "The paper configuration (29.5 M parameters) was not trained: this session had no GPU, and on "
            "2 CPU cores one of its training steps takes ~5 s.", ""]
    out += _layouts(ev)
    roles = {sc["name"]: sc["role"] for sc in listed or []}
    out += _scene_kinds(ev, roles)
    out += ["## Inference time (ONNX Runtime, CPU)", "",
            f"{bench['threads']} threads, median over repeated runs, load average {bench['load']:.1f} during the run.", "",
            "| variant | params | GMAC/link | 1 link | 18 links |", "|---|---|---|---|---|"]
    for v, r in bench["rows"].items():
        mark = " (this model)" if v == name else ""
        out.append(f"| {v}{mark} | {r['params_M']:.2f} M | {r['gmac_per_link']:.3f} | {r['ms_1_link']:.1f} ms | "
                   f"{r['ms_18_links']:.1f} ms |")
    out += ["", "## Reproduce", "", "```"] + args.command + ["```", ""]
    print("\n".join(out))


if __name__ == "__main__":
    main()
