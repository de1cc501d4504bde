"""Benchmark: the cost of ScaR's extra feature layers in the live scar node (issue 10, item 2).

    .venv/bin/python benchmarks/bench_scar_layers.py [--snapshot 400] [--repeats 20] [--threads 2]

Runs the scar node's FramePipeline (features for the 18 links of the shipped crossroad,
reverse twins reused, ``--threads`` feature threads) on real simulated LiDAR scans of one
snapshot, with a model stand-in that returns zeros, so only feature extraction is timed.
Prints the median time per frame for the paper's 3 layers, for the layers that need no
points, for all of them (with the mirror residual), and for the specular layers, interleaved run by run so that
background load hits all alike.
"""

import argparse
import json
import time

import numpy as np


class ZeroModel:
    def __init__(self, layers):
        self.layers = tuple(layers)

    def predict(self, maps, boxes):
        return np.zeros((len(maps), 10, 10), np.float32)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshot", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import msgs
    from nodes.scar import FramePipeline, select_links
    from somv2v.world.lidar import LidarSimulator
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scene import World

    sc = load_scenario()
    world = World(sc, "high")
    sim = LidarSimulator(world)
    scans = {}
    for v in sc.link_vehicles():
        s = sim.scan(v, args.snapshot)
        scans[v] = msgs.LidarScan(msgs.Header(0, 0, v, 0), v, 0, s.pose, s.velocity, s.points)
    links = select_links(sc, "all")
    sets = {"paper (3)": (), "antennas+excess+occupancy+cell_size": ("antennas", "excess", "occupancy", "cell_size"),
            "all incl. mirror": ("antennas", "excess", "occupancy", "cell_size", "mirror"),
            "specular+specular2+antennas+excess": ("specular", "specular2", "antennas", "excess")}
    from somv2v.scar import specular
    specular.warm_up()  # the node compiles it in the background at start
    pipes = {k: FramePipeline(links, ZeroModel(v), threads=args.threads) for k, v in sets.items()}
    times = {k: [] for k in sets}
    for p in pipes.values():
        p.run(scans, 0)  # warm-up
    for _ in range(args.repeats):
        for k, p in pipes.items():
            t0 = time.perf_counter()
            p.run(scans, 0)
            times[k].append((time.perf_counter() - t0) * 1e3)
    pts = sum(len(s.points) for s in scans.values())
    print(f"scar features, 18 links (9 unique pairs), {args.threads} threads, snapshot {args.snapshot}, "
          f"{pts} LiDAR points; median of {args.repeats}")
    res = {}
    for k in sets:
        res[k] = float(np.median(times[k]))
        print(f"  {k:<40} {res[k]:7.1f} ms / frame")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"ms_per_frame": res, "snapshot": args.snapshot, "threads": args.threads}, f, indent=1)


if __name__ == "__main__":
    main()
