"""Do the scar node's feature calls overlap in two threads? (issue 13, item 1)

    .venv/bin/python benchmarks/bench_feature_threads.py [--snapshot 400] [--repeats 5]

On the 15 vehicle pairs of one crossroad snapshot (real simulated LiDAR), times per pair, one
thread against a pool of two, alternated run by run (best of ``--repeats``): ``link_features``
(as the node calls it) with the paper's 3 layers, with the morning's shipped layers (specular,
specular2, antennas, excess: one fused compiled call), with the default's (those + sbr), and
``raylaunch.sbr_layer`` alone; and, for reference, a pure
numba ``nogil`` loop of about the same length, which shows what two threads can give on this
machine. A call whose compiled kernels release the GIL but whose Python and numpy around them
do not scales by less: that share runs one thread at a time.
"""
import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshot", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    import os

    import numba

    from somv2v.scar import features_kernel, raylaunch, specular
    from somv2v.scar.features import FeatureConfig, VehicleCloud, link_features
    from somv2v.world.lidar import LidarSimulator
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scene import World

    features_kernel.warm_up()
    specular.warm_up()
    raylaunch.warm_up()
    sc = load_scenario()
    sim = LidarSimulator(World(sc, "high"))
    cfg = FeatureConfig()
    clouds, poses = {}, {}
    for v in sc.link_vehicles():
        s = sim.scan(v, args.snapshot)
        clouds[v], poses[v] = VehicleCloud.from_scan(s.points, s.pose, cfg), s.pose[:3]
    vs = list(clouds)
    pairs = [(a, b) for i, a in enumerate(vs) for b in vs[i + 1:]]
    pts = {p: np.asarray(link_features(clouds[p[0]], clouds[p[1]], poses[p[0]], poses[p[1]], cfg, ("specular",))
                         .valid_points) for p in pairs}
    box = {p: link_features(clouds[p[0]], clouds[p[1]], poses[p[0]], poses[p[1]], cfg, ()).box for p in pairs}

    @numba.njit(nogil=True)
    def spin(n):
        s = 0.0
        for i in range(n):
            s += np.sqrt(i * 1.0001) * 1e-9
        return s
    spin(10)

    jobs = {
        # keep_points=False, as the scar node calls it
        "link_features, paper's 3": lambda p: link_features(clouds[p[0]], clouds[p[1]], poses[p[0]], poses[p[1]], cfg,
                                                           (), keep_points=False),
        "link_features, + specular, specular2, antennas, excess": lambda p: link_features(
            clouds[p[0]], clouds[p[1]], poses[p[0]], poses[p[1]], cfg, ("specular", "specular2", "antennas", "excess"),
            keep_points=False),
        "link_features, the afternoon's layers (+ sbr)": lambda p: link_features(
            clouds[p[0]], clouds[p[1]], poses[p[0]], poses[p[1]], cfg,
            ("specular", "specular2", "sbr", "antennas", "excess"), keep_points=False),
        "link_features, the default's layers (+ sbr, sbr_image)": lambda p: link_features(
            clouds[p[0]], clouds[p[1]], poses[p[0]], poses[p[1]], cfg,
            ("specular", "specular2", "sbr", "sbr_image", "antennas", "excess"), keep_points=False),
        "raylaunch.sbr_layers (sbr, sbr_image)": lambda p: raylaunch.sbr_layers(pts[p], box[p], poses[p[0]], poses[p[1]],
                                                                              cfg.grid, ("sbr", "sbr_image")),
        "raylaunch.sbr_layer": lambda p: raylaunch.sbr_layer(pts[p], box[p], poses[p[0]], poses[p[1]], cfg.grid),
        "pure numba nogil loop (reference)": lambda p: spin(300_000),
    }
    pool = ThreadPoolExecutor(2)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} on {os.cpu_count()} cores; {len(pairs)} pairs of snapshot {args.snapshot}; "
          f"best of {args.repeats}, ms per pair")
    for name, job in jobs.items():
        best = {1: np.inf, 2: np.inf}
        for _ in range(args.repeats):
            for threads in (1, 2):
                t0 = time.perf_counter()
                if threads == 1:
                    for p in pairs:
                        job(p)
                else:
                    list(pool.map(job, pairs))
                best[threads] = min(best[threads], (time.perf_counter() - t0) * 1e3 / len(pairs))
        print(f"  {name:<56} 1 thread {best[1]:6.3f}  2 threads {best[2]:6.3f}   speed-up {best[1] / best[2]:4.2f}x")


if __name__ == "__main__":
    main()
