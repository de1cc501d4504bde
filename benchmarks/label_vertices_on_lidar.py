"""Does the LiDAR see the label's scatterers, with the right surface normal? (issue 10, the sbr layer)

    .venv/bin/python benchmarks/label_vertices_on_lidar.py --data DATA [--vtd high] [--scenes val] [--samples 150]

For a random sample of links of the scenes with role ``--scenes`` (seed 0), re-selects each link's
label paths as the dataset builder does (``strongest_paths``: specular, within 40 dB, at most 64),
regenerates the LiDAR, and for every label vertex inside the VR and the box reports, per bounce
order: the share on a LiDAR surface cell (>= 3 points in its 80 x 80 feature cell) and within one
cell of one, and the |sin| residual between that cell's fitted surface normal
(``specular.surface_stats``) and the bisector of the path's own incoming and outgoing directions
(x-y), i.e. how well the LiDAR's geometry predicts the reflection the ray tracer found.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--scenes", default="val", choices=("train", "val", "test"), help="scene role")
    ap.add_argument("--samples", type=int, default=150)
    args = ap.parse_args()

    from scar_roc import scene_split
    from somv2v.scar.features import FeatureConfig, cell_index, in_vr
    from somv2v.scar.specular import MIN_POINTS, surface_stats
    from somv2v.world.dataset import is_multiscene, scene_names
    from somv2v.world.raytrace import LinkPaths
    from somv2v.world.scatterers import scatterer_hits, strongest_paths

    root, cfg, g = Path(args.data), FeatureConfig(), FeatureConfig().grid
    if not is_multiscene(root):
        raise SystemExit(f"{root}: not a multi-scene dataset")
    # a scene of role val or test holds only that split; the train scenes' own train split
    d, store = scene_split(root, args.vtd, args.scenes, scene_names(root, args.scenes), args.samples, points=True)
    stats = {o: {"n": 0, "on": 0, "near": 0, "res": []} for o in (1, 2, 3)}
    shards = {}
    for i in range(len(d["labels"])):
        if d["shard"][i] not in shards:
            with np.load(d["shard"][i]) as z:
                shards = {d["shard"][i]: dict(z)}  # samples are sorted: one shard at a time
        z, li = shards[d["shard"][i]], int(d["link"][i])
        paths = LinkPaths.of_shard_link(z, li)
        kind, obj, vert = paths.kind, paths.obj, paths.vertices
        box, tx, rx = (np.asarray(d[k][i], np.float64) for k in ("boxes", "tx_pos", "rx_pos"))
        n, _, _, th = surface_stats(np.asarray(store.valid(i), np.float32), box, g)
        n, th = n.reshape(g, g), th.reshape(g, g)
        pad = np.pad(n, 1)
        near = np.max([pad[1 + u:g + 1 + u, 1 + v:g + 1 + v] for u in (-1, 0, 1) for v in (-1, 0, 1)], 0)
        for p in strongest_paths(paths):
            sel = scatterer_hits(kind[p], obj[p])  # ground hits are not scatterers
            order = int(sel.sum())
            if not order:
                continue
            hops = [k for k in range(vert.shape[1]) if kind[p][k] > 0]
            chain = [tx] + [vert[p][k].astype(float) for k in hops] + [rx]  # ground bounces included
            for j, k in enumerate(hops):
                v = vert[p][k].astype(float)
                if not sel[k] or not in_vr(v[None], tx, rx, cfg)[0]:
                    continue
                ix, iy, inside = cell_index(v[None, :2], box, g)
                if not inside[0]:
                    continue
                ix, iy = int(ix[0]), int(iy[0])
                st = stats[order]
                st["n"] += 1
                st["on"] += n[ix, iy] >= MIN_POINTS
                st["near"] += near[ix, iy] >= MIN_POINTS
                u1, u2 = chain[j][:2] - v[:2], chain[j + 2][:2] - v[:2]
                bis = u1 / np.linalg.norm(u1) + u2 / np.linalg.norm(u2)
                if n[ix, iy] >= MIN_POINTS and np.linalg.norm(bis) > 1e-6:
                    bis /= np.linalg.norm(bis)
                    st["res"].append(abs(np.cos(th[ix, iy]) * bis[0] + np.sin(th[ix, iy]) * bis[1]))
    print(f"{args.vtd} VTD, {args.scenes} scenes, {len(d['labels'])} links")
    for o, st in stats.items():
        r = np.array(st["res"]) if st["res"] else np.array([np.nan])
        print(f"  order {o}: {st['n']} label vertices; on a LiDAR surface cell {100 * st['on'] / max(st['n'], 1):.1f} %, "
              f"within one cell {100 * st['near'] / max(st['n'], 1):.1f} %; normal residual |sin| median "
              f"{np.median(r):.3f}, < 0.05 for {100 * np.mean(r < 0.05):.0f} %, < 0.15 for {100 * np.mean(r < 0.15):.0f} %")


if __name__ == "__main__":
    main()
