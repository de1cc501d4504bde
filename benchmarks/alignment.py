"""How well the ray-traced scatterers sit on what the LiDAR sees (the alignment ScaR relies on).

For sampled snapshots of a built dataset, recompute the link's LiDAR clouds (deterministic),
and measure for every label scatterer (inside the VR and the box) the distance to the nearest
LiDAR point of the merged Tx+Rx cloud (before the ground/height filters: a scatterer on a
wall above H_h is still seen).

    .venv/bin/python benchmarks/alignment.py --data data --vtd high --samples 30
"""

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data")
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--samples", type=int, default=30)
    args = ap.parse_args()
    from somv2v.scar.features import FeatureConfig, in_vr
    from somv2v.world.dataset import load_shard, read_manifest, shard_paths
    from somv2v.world.lidar import LidarConfig, LidarSimulator, sensor_to_world
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scene import World

    man = read_manifest(Path(args.data), args.vtd)
    sc = load_scenario(man["scenario"] if Path(man["scenario"]).is_file() else None)
    cfg = man["config"]
    world = World(sc, args.vtd)
    sim = LidarSimulator(world, LidarConfig(**cfg["lidar"]), seed=cfg["lidar_seed"])
    fcfg = FeatureConfig(**cfg["features"])
    files = shard_paths(Path(args.data), args.vtd)
    pick = np.linspace(0, len(files) - 1, min(args.samples, len(files))).astype(int)
    dists = []
    for i in pick:
        z = load_shard(files[i])
        snap = int(z["snapshot"])
        clouds = {}
        for n in sc.link_vehicles():
            s = sim.scan(n, snap)
            clouds[n] = sensor_to_world(s.points, s.pose)
        for li, ln in enumerate(sc.links):
            sca = z["scatterers"][z["scat_offsets"][li]:z["scat_offsets"][li + 1]].astype(float)
            if not len(sca):
                continue
            sca = sca[in_vr(sca, z["tx_pos"][li], z["rx_pos"][li], fcfg)]
            if not len(sca):
                continue
            tree = cKDTree(np.concatenate([clouds[ln.tx], clouds[ln.rx]]))
            dists.append(tree.query(sca)[0])
    d = np.concatenate(dists)
    print(f"{args.vtd} VTD, {len(pick)} snapshots x 18 links, {len(d)} scatterers inside the VR: distance to "
          f"the nearest LiDAR point median {np.median(d):.2f} m, p90 {np.percentile(d, 90):.2f} m; "
          f"within 0.5 m {100 * (d < 0.5).mean():.1f} %, within 1 m {100 * (d < 1).mean():.1f} %, "
          f"within 2 m {100 * (d < 2).mean():.1f} %")


if __name__ == "__main__":
    main()
