"""What the ray layers miss, and what their false alarms are (issue 10, the sbr / sbr_image layers)

    .venv/bin/python benchmarks/ray_layer_misses.py --data DATA [--vtd high] [--samples 200] [--json OUT]

On a random sample of held-out validation links (seed 0, as ``layer_roc.py``; the LiDAR
regenerated), with the launch of ``somv2v/scar/raylaunch.py`` as the node runs it:

1. **Capture.** For each label path (``strongest_paths``, specular, ground hits excluded), per
   bounce order: is every vertex near a solid LiDAR cell (3 x 3), and did the launch capture a
   vertex-cell sequence within one cell of the path's own cells (``_launch``'s sequence keys)?
2. **False alarms.** Every captured sequence is solved by the image method as ``_refine`` does (a
   numpy twin here; the cells it marks are checked equal to the ``sbr_image`` layer). Each kept path
   is checked against the scenario's own geometry in 2-D: do its vertices lie on a building
   footprint's edge (0.25 m), and do its segments clear the buildings, the tree trunks and the
   vehicles taller than the antennas at that snapshot? Paths with a vertex in a label-zero cell are
   the false alarms; their off-wall vertices are put to the nearest tree, tall vehicle or neither.

A diagnostic, not a model: nothing is fitted.
"""
from __future__ import annotations

import argparse
import collections
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def solid_cells(pts, box, tx, rx, g, sums):
    """The launch's inputs as ``raylaunch._layers`` / ``_sbr_grid`` make them."""
    from somv2v.scar import raylaunch as rl
    from somv2v.scar.specular import MIN_POINTS, stats_from_sums
    n, mx, my, th = (np.asarray(a, np.float64).reshape(g, g) for a in stats_from_sums(*sums))
    top, bottom = np.full(g * g, -np.inf), np.full(g * g, np.inf)
    p = np.asarray(pts, np.float32).astype(np.float64)
    rl._heights(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), np.ascontiguousarray(p[:, 2]),
                np.ones(len(p), np.bool_), False, box, g, top, bottom)
    solid, lo = rl.solid_heights(top, bottom, tx, rx)
    refl = (n >= MIN_POINTS) & (solid.reshape(g, g) >= lo)  # _sbr_grid's rule, as numpy
    nxs, nys = np.where(refl, -np.sin(th), 0.0), np.where(refl, np.cos(th), 0.0)
    return refl, nxs, nys, np.nan_to_num(mx), np.nan_to_num(my), th


def captured_sequences(refl, nxs, nys, mx, my, box, tx, rx, g):
    """The distinct vertex-cell sequences (in Tx -> Rx order) that the two launches bring within
    ``IMAGE_RECEPTION_M`` of the other antenna."""
    from somv2v.scar import raylaunch as rl
    seqs = set()
    for (s, e, rev) in ((tx, rx, False), (rx, tx, True)):
        _, keys = rl.launch((refl, nxs, nys, mx, my), box, s, e, rev=rev)
        mask = (1 << rl.KEY_BITS) - 1
        for key in keys:
            cells, d = [], 0
            while d < 3 and (int(key) >> (rl.KEY_BITS * d)) & mask:
                c = ((int(key) >> (rl.KEY_BITS * d)) & mask) - 1
                cells.append((c // g, c % g))
                d += 1
            seqs.add(tuple(cells))
    return seqs


def solve(cells, refl, mx, my, th, box, s, e, g):
    """``raylaunch._refine`` for one sequence (from s to e): (the vertices, whether every vertex passes
    on its own cell), or None when not kept."""
    from somv2v.scar import raylaunch as rl
    cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
    imgs = [np.asarray(s[:2], float)]
    for c in cells:
        nn = np.array([-math.sin(th[c]), math.cos(th[c])])
        imgs.append(imgs[-1] - 2.0 * np.dot(imgs[-1] - (mx[c], my[c]), nn) * nn)
    target, verts = np.asarray(e[:2], float), [None] * len(cells)
    for j in range(len(cells) - 1, -1, -1):
        c = cells[j]
        nn = np.array([-math.sin(th[c]), math.cos(th[c])])
        dv = target - imgs[j + 1]
        den = float(np.dot(dv, nn))
        if abs(den) < 1e-9:
            return None
        u = float(np.dot(np.array([mx[c], my[c]]) - imgs[j + 1], nn)) / den
        if not 1e-6 < u < 1.0 - 1e-6:
            return None
        target = verts[j] = imgs[j + 1] + u * dv
    tol = rl.IMAGE_LINE_CELLS * max(cw, ch) + 0.1
    own = 0
    for v, c in zip(verts, cells):
        a, b = int(math.floor((v[0] - box[0]) / cw)), int(math.floor((v[1] - box[1]) / ch))
        ok = False
        for aa in range(a - 1, a + 2):
            for bb in range(b - 1, b + 2):
                if 0 <= aa < g and 0 <= bb < g and refl[aa, bb] and abs(math.sin(th[aa, bb] - th[c])) <= rl.IMAGE_ANGLE_SIN:
                    t2 = th[aa, bb]
                    hit = abs(-(v[0] - mx[aa, bb]) * math.sin(t2) + (v[1] - my[aa, bb]) * math.cos(t2)) < tol
                    ok |= hit
                    own += hit and (aa, bb) == (a, b)
        if not ok:
            return None
    return verts, own == len(verts)


def seg_hits_box(a, b, bx, shrink):
    lo, hi = np.array(bx[:2]) + shrink, np.array(bx[2:]) - shrink
    d, t0, t1 = b - a, 0.0, 1.0
    for k in range(2):
        if abs(d[k]) < 1e-12:
            if a[k] < lo[k] or a[k] > hi[k]:
                return False
            continue
        u, w = sorted(((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]))
        t0, t1 = max(t0, u), min(t1, w)
        if t0 > t1:
            return False
    return True


def on_wall(v, buildings, tol=0.25):
    for x0, y0, x1, y1 in buildings:
        if y0 - tol <= v[1] <= y1 + tol and (abs(v[0] - x0) < tol or abs(v[0] - x1) < tol):
            return True
        if x0 - tol <= v[0] <= x1 + tol and (abs(v[1] - y0) < tol or abs(v[1] - y1) < tol):
            return True
    return False


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--json")
    args = ap.parse_args()

    from scar_roc import scene_split
    from somv2v.scar import raylaunch, specular
    from somv2v.scar.features import FeatureConfig, label_cell_area
    from somv2v.world.dataset import is_multiscene, read_scenes, scene_names
    from somv2v.world.raytrace import LinkPaths
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scatterers import scatterer_hits, strongest_paths
    from somv2v.world.scene import World

    root = Path(args.data)
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset (no held-out scenes)")
    g, s = FeatureConfig().grid, FeatureConfig().label_grid
    specular.warm_up()
    raylaunch.warm_up()
    scen = {x["name"]: x["scenario"] for x in read_scenes(root)}
    d, store = scene_split(root, args.vtd, "val", scene_names(root, "val"), args.samples, points=True)
    worlds, geo = {}, {}
    cap = {o: collections.Counter() for o in (1, 2, 3)}
    fa = collections.Counter()
    off = collections.Counter()
    shards, mismatched = {}, 0
    for i in range(len(d["labels"])):
        name = str(d["scene"][i])
        if name not in geo:
            sc = load_scenario(scen[name])
            trunks = [] if sc.trees is None else [(x - sc.trees.trunk_width / 2, y - sc.trees.trunk_width / 2,
                                                   x + sc.trees.trunk_width / 2, y + sc.trees.trunk_width / 2)
                                                  for x, y in sc.trees.positions()]
            geo[name] = (np.array([b.footprint for b in sc.buildings], float).reshape(-1, 4),
                         np.array(trunks, float).reshape(-1, 4))
            worlds[name] = World(sc, args.vtd)
        buildings, trunks = geo[name]
        box, tx, rx = (np.asarray(d[k][i], np.float64) for k in ("boxes", "tx_pos", "rx_pos"))
        pts = np.asarray(store.valid(i), np.float32)
        p64 = pts.astype(np.float64)
        sums = tuple(np.zeros(g * g) for _ in range(6))  # what surface_stats sums (compiled, after warm_up)
        specular._surface_sums(np.ascontiguousarray(p64[:, 0]), np.ascontiguousarray(p64[:, 1]),
                               np.ones(len(p64), np.bool_), False, box, g, *sums)
        refl, nxs, nys, mx, my, th = solid_cells(pts, box, tx, rx, g, sums)
        seqs = captured_sequences(refl, nxs, nys, mx, my, box, tx, rx, g)
        # 1. capture of the label's paths
        if d["shard"][i] not in shards:
            with np.load(d["shard"][i]) as z:
                shards = {d["shard"][i]: dict(z)}
        paths = LinkPaths.of_shard_link(shards[d["shard"][i]], int(d["link"][i]))
        cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
        for p in strongest_paths(paths):
            hit = scatterer_hits(paths.kind[p], paths.obj[p])
            order = int(hit.sum())
            if not order:
                continue
            cells = [(int(math.floor((v[0] - box[0]) / cw)), int(math.floor((v[1] - box[1]) / ch)))
                     for v in paths.vertices[p][hit][:, :2].astype(float)]
            if not all(0 <= a < g and 0 <= b < g for a, b in cells):
                continue
            cap[order]["paths"] += 1
            cap[order]["near a solid cell"] += all(refl[max(a - 1, 0):a + 2, max(b - 1, 0):b + 2].any() for a, b in cells)
            cap[order]["captured"] += any(len(q) == order and all(abs(x[0] - c[0]) <= 1 and abs(x[1] - c[1]) <= 1
                                                                  for x, c in zip(q, cells)) for q in seqs)
        # 2. solved paths against the scene's geometry
        first = tx[0] < rx[0] or (tx[0] == rx[0] and tx[1] <= rx[1])
        a_, b_ = (tx, rx) if first else (rx, tx)
        marks = np.zeros((g, g))
        lab = (np.rint(d["labels"][i] * label_cell_area(box, s)) >= 1).ravel()
        w = worlds[name]
        tall = []
        for vn, veh in w.vehicles.items():
            if veh.size[2] <= max(tx[2], rx[2]):
                continue
            lo, hi = w.vehicle_mesh_at(vn, int(d["snapshot"][i])).bounds
            if min(np.hypot(*(0.5 * (lo[:2] + hi[:2]) - q[:2])) for q in (tx, rx)) > 0.5:  # not the link's own
                tall.append((lo[0], lo[1], hi[0], hi[1]))
        tall = np.array(tall, float).reshape(-1, 4)
        for q in seqs:
            cells = q if first else q[::-1]
            solved = solve(cells, refl, mx, my, th, box, a_, b_, g)
            if solved is None:
                continue
            verts, strict = solved
            for v in verts:
                marks[min(max(int(math.floor((v[0] - box[0]) / cw)), 0), g - 1),
                      min(max(int(math.floor((v[1] - box[1]) / ch)), 0), g - 1)] += 1 + raylaunch.IMAGE_OWN_CELL_BONUS * strict
            lc = [min(max(int((v[0] - box[0]) / (box[2] - box[0]) * s), 0), s - 1) * s
                  + min(max(int((v[1] - box[1]) / (box[3] - box[1]) * s), 0), s - 1) for v in verts]
            kind = "label non-zero" if all(lab[c] for c in lc) else "false alarm"
            chain = [a_[:2]] + list(verts) + [b_[:2]]
            walls = all(on_wall(v, buildings) for v in verts)
            clear = lambda boxes, sh: not any(seg_hits_box(chain[j], chain[j + 1], bx, sh)  # noqa: E731
                                              for j in range(len(chain) - 1) for bx in boxes)
            fa[(kind, "paths")] += 1
            fa[(kind, "valid among the buildings")] += walls and clear(buildings, 0.05)
            fa[(kind, "and past the trunks")] += walls and clear(buildings, 0.05) and clear(trunks, 0.0)
            fa[(kind, "and past the tall vehicles")] += (walls and clear(buildings, 0.05) and clear(trunks, 0.0)
                                                        and clear(tall, 0.0))
            if kind == "false alarm":
                for v in verts:
                    if on_wall(v, buildings):
                        continue
                    near_tree = len(trunks) and np.min(np.hypot(*(0.5 * (trunks[:, :2] + trunks[:, 2:]) - v).T)) < 2.2
                    near_car = any(b[0] - 0.5 <= v[0] <= b[2] + 0.5 and b[1] - 0.5 <= v[1] <= b[3] + 0.5 for b in tall)
                    off["tree" if near_tree else ("tall vehicle" if near_car else "other")] += 1
        layer = raylaunch.sbr_layers(pts, box, tx, rx, g, ("sbr_image",))["sbr_image"]
        mismatched += not np.array_equal(layer, marks)
    res = {"vtd": args.vtd, "samples": len(d["labels"]), "links where the numpy twin differs from sbr_image": mismatched,
           "capture": {o: dict(c) for o, c in cap.items()}, "solved paths": {f"{k[0]}: {k[1]}": v for k, v in fa.items()},
           "off-wall vertices of false-alarm paths": dict(off)}
    print(f"{args.vtd} VTD, {len(d['labels'])} held-out validation links; the numpy twin's marks differ from "
          f"sbr_image on {mismatched} links")
    for o, c in cap.items():
        n = max(c["paths"], 1)
        print(f"  order {o}: {c['paths']} label paths; near a solid cell {100 * c['near a solid cell'] / n:.1f} %, "
              f"captured {100 * c['captured'] / n:.1f} %")
    for kind in ("label non-zero", "false alarm"):
        n = max(fa[(kind, "paths")], 1)
        print(f"  solved paths, {kind}: {fa[(kind, 'paths')]}; valid among the buildings "
              f"{100 * fa[(kind, 'valid among the buildings')] / n:.1f} %, and past the trunks "
              f"{100 * fa[(kind, 'and past the trunks')] / n:.1f} %, and past the tall vehicles "
              f"{100 * fa[(kind, 'and past the tall vehicles')] / n:.1f} %")
    print(f"  off-wall vertices of false-alarm paths: {dict(off)}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
