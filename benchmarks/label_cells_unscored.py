"""Which label cells does the sbr_image layer miss entirely, and on what do their scatterers lie? (issue 10)

    .venv/bin/python benchmarks/label_cells_unscored.py --data DATA [--vtd high] [--samples 200] [--json OUT] \
        [--model somv2v/data/scar_default.onnx]

On a random sample of held-out validation links (seed 0, as ``layer_roc.py``; the LiDAR
regenerated), every label non-zero cell (round(xi * area) >= 1, 10 x 10 grid) is put in one class by
the label scatterers it holds: the lowest bounce order among them, the object it lies on (a
building, a tree, the Tx's or Rx's own vehicle, another vehicle taller than 0.9 x the lower antenna
-- the launch's solid rule -- or a lower one) and whether that path also bounces on the ground.
Printed per class: how many such cells, and how many of them get sbr_image score 0 (summed over the
cell's 8 x 8 feature cells): what no ranking of that layer can recover. Also the recall at 1 % false
alarms, and the share of the false alarms at that threshold that border a non-zero cell.
Also how many non-zero cells hold only paths with a vertex outside the VR ellipse or the box (which
the layer, launched over the VR's points, cannot trace: the ``sbr_wide`` layer's reason).
With ``--model``, also how many cells of each class that model misses at its own cut (predicted
count round(xi * area) < 1): whether the network's misses are the layer's unscored cells or cells
the layer scores but the network ranks below its cut. A diagnostic: nothing is fitted.
"""
from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--json")
    ap.add_argument("--model", help="also count the cells this ONNX model misses at its cut")
    args = ap.parse_args()

    from scipy import ndimage

    from scar_roc import scene_split
    from somv2v.scar import raylaunch
    from somv2v.scar.features import FeatureConfig, extra_layers, in_vr, label_cell_area
    from somv2v.world.dataset import is_multiscene, read_scenes, scene_names
    from somv2v.world.raytrace import LinkPaths
    from somv2v.world.scatterers import scatterer_hits, strongest_paths
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scene import World

    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    g, s = FeatureConfig().grid, FeatureConfig().label_grid
    k = g // s
    raylaunch.warm_up()
    model = None
    if args.model:
        from somv2v.scar import specular
        from somv2v.scar.infer import ScarModel
        model = ScarModel.load(args.model)
        specular.warm_up()
    missed = collections.Counter()
    scen = {x["name"]: x["scenario"] for x in read_scenes(root)}
    d, store = scene_split(root, args.vtd, "val", scene_names(root, "val"), args.samples, points=True)
    cells, unscored = collections.Counter(), collections.Counter()
    beyond = collections.Counter()   # cells whose every path leaves the VR or the box (the sbr_wide layer's reason)
    fcfg = FeatureConfig()
    scores, positives, worlds = [], [], {}
    for i in range(len(d["labels"])):
        name = str(d["scene"][i])
        if name not in worlds:
            worlds[name] = World(load_scenario(scen[name]), args.vtd)
        w = worlds[name]
        box, tx, rx = (np.asarray(d[q][i], np.float64) for q in ("boxes", "tx_pos", "rx_pos"))
        score = raylaunch.sbr_layers(store.valid(i), box, tx, rx, g, ("sbr_image",))["sbr_image"]
        score = score.reshape(s, k, s, k).sum((1, 3))
        pos = np.rint(d["labels"][i] * label_cell_area(box, s)) >= 1
        hit_by_model = None
        if model is not None:   # the input as evaluate builds it: the stored maps, then the extra layers
            maps = d["features"][i].astype(np.float32)
            x = np.concatenate([maps, extra_layers(maps[0], box, tx, rx, model.layers, store.valid(i),
                                                  store.around(i))])[None]
            hit_by_model = np.rint(model.predict(x, box[None])[0] * label_cell_area(box, s)) >= 1
        scores.append(score)
        positives.append(pos)
        with np.load(d["shard"][i]) as z:
            paths = LinkPaths.of_shard_link(dict(z), int(d["link"][i]))
        held = collections.defaultdict(set)   # label cell -> {(order, no ground, object kind)}
        inside = collections.defaultdict(bool)   # label cell -> some path through it has every vertex in the VR and box
        for p in strongest_paths(paths):
            hit = scatterer_hits(paths.kind[p], paths.obj[p])
            ground = bool(((paths.kind[p] > 0) & (paths.obj[p] == 0)).any())
            vs = paths.vertices[p][hit]
            all_in = bool((in_vr(vs, tx, rx, fcfg) & (vs[:, 0] >= box[0]) & (vs[:, 0] <= box[2])
                           & (vs[:, 1] >= box[1]) & (vs[:, 1] <= box[3])).all())
            for o, v in zip(paths.obj[p][hit], paths.vertices[p][hit]):
                a = int((v[0] - box[0]) / (box[2] - box[0]) * s)
                b = int((v[1] - box[1]) / (box[3] - box[1]) * s)
                if not (0 <= a < s and 0 <= b < s):
                    continue
                obj = w.object_names[o]
                if obj.startswith(("building", "tree")):
                    kind = obj.split("_")[0]
                else:
                    lo, hi = w.vehicle_mesh_at(obj, int(d["snapshot"][i])).bounds
                    own = min(np.hypot(*(0.5 * (lo[:2] + hi[:2]) - q[:2])) for q in (tx, rx)) < 0.5
                    tall = w.vehicles[obj].size[2] > raylaunch.SBR_HEIGHT_FRACTION * min(tx[2], rx[2])
                    kind = "own vehicle" if own else ("tall vehicle" if tall else "low vehicle")
                held[(a, b)].add((int(hit.sum()), ground, kind))
                inside[(a, b)] |= all_in
        for (a, b), kinds in held.items():
            if pos[a, b]:
                order, ground, kind = min(kinds)   # the cell's lowest-order scatterer, a ground-free path first
                key = f"{kind}, order {order}{', with a ground bounce' if ground else ''}"
                cells[key] += 1
                unscored[key] += int(score[a, b] == 0)
                beyond["cells"] += int(not inside[(a, b)])
                beyond["score 0"] += int(not inside[(a, b)] and score[a, b] == 0)
                if hit_by_model is not None:
                    missed[key] += int(not hit_by_model[a, b])
                    missed[key + " | layer score 0"] += int(not hit_by_model[a, b] and score[a, b] == 0)
    S, P = np.array(scores), np.array(positives)
    thr = np.sort(S[~P])[-max(1, int(0.01 * (~P).sum()))]   # the 1 % false-alarm threshold
    fa = (S >= thr) & ~P
    border = np.array([ndimage.binary_dilation(p, np.ones((3, 3))) & ~p for p in P])
    res = {"vtd": args.vtd, "samples": len(S), "positive_cells": int(P.sum()), "unscored_positive_cells": int((P & (S == 0)).sum()),
           "recall_at_fa_1pct": float((S >= thr)[P].mean()), "false_alarms_bordering_a_positive": float((fa & border).sum() / max(fa.sum(), 1)),
           "classes": {c: {"cells": n, "score 0": unscored[c]} for c, n in cells.most_common()},
           "every_path_leaves_the_vr": dict(beyond)}
    if model is not None:
        res["model"] = str(args.model)
        for c in cells:
            res["classes"][c]["model misses"] = missed[c]
            res["classes"][c]["model misses, layer score 0"] = missed[c + " | layer score 0"]
    print(f"{args.vtd} VTD, {len(S)} held-out validation links: {res['positive_cells']} label non-zero cells, "
          f"{res['unscored_positive_cells']} with sbr_image score 0; recall at 1 % false alarms "
          f"{100 * res['recall_at_fa_1pct']:.1f} %, of those false alarms {100 * res['false_alarms_bordering_a_positive']:.0f} % "
          f"border a non-zero cell")
    print(f"  {beyond['cells']} of the {sum(cells.values())} classified non-zero cells hold only paths with a vertex "
          f"outside the VR or the box; {beyond['score 0']} of them have sbr_image score 0")
    for c, n in cells.most_common():
        extra = (f"; the model misses {missed[c]:4d} ({100 * missed[c] / n:3.0f} %), "
                 f"{missed[c + ' | layer score 0']} of them at score 0" if model is not None else "")
        print(f"  {c:<44} {n:5d} cells, score 0: {unscored[c]:4d} ({100 * unscored[c] / n:3.0f} %){extra}")
    if model is not None:
        m, z = sum(missed[c] for c in cells), sum(missed[c + " | layer score 0"] for c in cells)
        print(f"  the model misses {m} of the {sum(cells.values())} classified non-zero cells: {z} with layer score 0, "
              f"{m - z} that the layer scores")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
