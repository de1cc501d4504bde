"""From which bounce order do the label's scatterers come? (issue 10: what a first-order layer can carry)

    .venv/bin/python benchmarks/label_bounce_orders.py --data DATA [--vtd high] [--scenes val] [--every 3]

For the shards of the scenes with role ``--scenes`` (every ``--every``-th shard), re-selects each
link's label paths exactly as the dataset builder does (``somv2v.world.scatterers.strongest_paths``:
specular, within 40 dB, at most 64) and counts the label points (inside the VR and the box) by the
number of non-ground interactions of their path, and the label's non-zero cells that hold at least
one first-order point against those that hold only higher-order ones.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--scenes", default="val", help="scene role: train, val or test")
    ap.add_argument("--every", type=int, default=3)
    args = ap.parse_args()

    from somv2v.scar.features import FeatureConfig, cell_index, in_vr
    from somv2v.world.dataset import scene_names
    from somv2v.world.raytrace import LinkPaths
    from somv2v.world.scatterers import scatterer_hits, strongest_paths

    cfg = FeatureConfig()
    root = Path(args.data)
    names = scene_names(root, args.scenes)
    shards = sorted(p for n in names for p in (root / n / args.vtd).glob("snap_*.npz"))[::args.every]
    points, cells = {}, {"with a first-order point": 0, "higher orders only": 0}
    for f in shards:
        with np.load(f) as z:
            z = dict(z)
        for li in range(len(z["boxes"])):
            paths = LinkPaths.of_shard_link(z, li)
            kind, obj, vert = paths.kind, paths.obj, paths.vertices
            box, tx, rx = (z[k][li].astype(float) for k in ("boxes", "tx_pos", "rx_pos"))
            lab = np.zeros(cfg.label_grid**2, int)
            for i in strongest_paths(paths):
                sel = scatterer_hits(kind[i], obj[i])  # ground hits are not scatterers
                order = int(sel.sum())
                if not order:
                    continue
                pts = vert[i][sel].astype(float)
                keep = in_vr(pts, tx, rx, cfg)
                ix, iy, inside = cell_index(pts[:, :2], box, cfg.label_grid)
                keep &= inside
                points[order] = points.get(order, 0) + int(keep.sum())
                np.bitwise_or.at(lab, (ix * cfg.label_grid + iy)[keep], 1 if order == 1 else 2)
            cells["with a first-order point"] += int(((lab & 1) > 0).sum())
            cells["higher orders only"] += int((lab == 2).sum())
    tot = sum(points.values())
    print(f"{args.vtd} VTD, {args.scenes} scenes, {len(shards)} shards")
    for k in sorted(points):
        print(f"  label points from {k}-bounce paths: {points[k]} ({100 * points[k] / max(tot, 1):.1f} %)")
    n = sum(cells.values())
    for k, v in cells.items():
        print(f"  non-zero label cells {k}: {v} ({100 * v / max(n, 1):.1f} %)")


if __name__ == "__main__":
    main()
