"""Benchmark: the cost of ScaR's extra feature layers in the live scar node (issue 10, item 2).

    .venv/bin/python benchmarks/bench_scar_layers.py [--snapshot 400] [--repeats 20] [--threads 2]

Runs the scar node's FramePipeline (features for the 18 links of the shipped crossroad,
reverse twins reused, ``--threads`` feature threads) on real simulated LiDAR scans of one
snapshot, with a model stand-in that returns zeros, so only feature extraction is timed.
Prints the median time per frame for the paper's 3 layers, for the layers that need no
points, for all of them (with the mirror residual), for the specular layers and for those with sbr, interleaved run by run so that
background load hits all alike.

Then the shipped model's layers (specular, specular2, antennas, excess) by today's node path
(``specular.link_layers``: one compiled, GIL-free pass on the clouds' columns and VR masks) against
the path before it (issue 13; kept here as ``BeforePipeline``: gather the valid points, then
``numpy_extra_layers``, numpy holding the GIL), at 1 and 2 feature threads, all four interleaved
run by run; medians, their ratios, and the load average (the machine is shared: read the ratios).
"""

import argparse
import json
import os
import time

import numpy as np


class ZeroModel:
    def __init__(self, layers):
        self.layers = tuple(layers)

    def predict(self, maps, boxes):
        return np.zeros((len(maps), 10, 10), np.float32)


def before_pipeline(FramePipeline):
    class BeforePipeline(FramePipeline):
        """The node's feature path before the fused kernel: link_features for the paper's maps with the
        valid points gathered (and cast to float32), numpy_extra_layers on them, concatenated. (The
        old code cast the float64 points to float32 twice; here once, so "before" is if anything
        a little fast.)"""

        def _features(self, world, scans, tx, rx):
            from somv2v.scar.features import link_features, numpy_extra_layers
            t, r = scans[tx].pose[:3], scans[rx].pose[:3]
            f = link_features(world[tx], world[rx], t, r, self.cfg, (), keep_points=True)
            f.maps = np.concatenate([f.maps, numpy_extra_layers(f.maps[0], f.box, t, r, self.model.layers,
                                                                f.valid_points)])
            return f
    return BeforePipeline


class Recording(ZeroModel):
    def predict(self, maps, boxes):
        self.last = maps
        return super().predict(maps, boxes)


def compare_paths(links, scans, repeats):
    """Shipped layers, before vs now, 1 and 2 feature threads, interleaved; medians in ms per frame."""
    from nodes.scar import FramePipeline
    shipped = ("specular", "specular2", "antennas", "excess")
    Before = before_pipeline(FramePipeline)
    pipes = {}
    for threads in (1, 2):
        pipes[("before", threads)] = Before(links, Recording(shipped), threads=threads)
        pipes[("now", threads)] = FramePipeline(links, Recording(shipped), threads=threads)
    for p in pipes.values():
        p.run(scans, 0)  # warm-up
    same = all(np.array_equal(pipes[("before", t)].model.last, pipes[("now", t)].model.last) for t in (1, 2))
    times = {k: [] for k in pipes}
    for _ in range(repeats):
        for k, p in pipes.items():
            t0 = time.perf_counter()
            p.run(scans, 0)
            times[k].append((time.perf_counter() - t0) * 1e3)
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"shipped layers {'+'.join(shipped)}: before (gathered points, numpy) vs now (specular.link_layers), "
          f"interleaved, median of {repeats}; same maps: {same}")
    for threads in (1, 2):
        b, n = med[("before", threads)], med[("now", threads)]
        print(f"  {threads} feature thread{'s' if threads > 1 else ' '}  before {b:6.1f}  now {n:6.1f} ms / frame"
              f"   before / now {b / n:4.2f}")
    print(f"  2 threads vs 1: before {med[('before', 1)] / med[('before', 2)]:4.2f}x, "
          f"now {med[('now', 1)] / med[('now', 2)]:4.2f}x")
    return {f"{k}_{t}threads": v for (k, t), v in med.items()}, same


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
            "specular+specular2+antennas+excess": ("specular", "specular2", "antennas", "excess"),
            "specular+specular2+sbr+antennas+excess": ("specular", "specular2", "sbr", "antennas", "excess"),
            "specular+specular2+sbr+sbr_image+antennas+excess": ("specular", "specular2", "sbr", "sbr_image", "antennas",
                                                                  "excess"),
            "sbr+sbr_image+antennas+excess": ("sbr", "sbr_image", "antennas", "excess")}
    from somv2v.scar import features_kernel, raylaunch, specular
    features_kernel.warm_up()  # the node compiles these in the background at start (the ray launch before it)
    specular.warm_up()
    raylaunch.warm_up()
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
    load = os.getloadavg()
    print(f"load average at the start (1/5/15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(f"scar features, 18 links (9 unique pairs), {args.threads} threads, snapshot {args.snapshot}, "
          f"{pts} LiDAR points; median of {args.repeats}")
    res = {}
    for k in sets:
        res[k] = float(np.median(times[k]))
        print(f"  {k:<50} {res[k]:7.1f} ms / frame")
    cmp, same = compare_paths(links, scans, args.repeats)
    load = os.getloadavg()
    print(f"load average at the end (1/5/15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"ms_per_frame": res, "snapshot": args.snapshot, "threads": args.threads,
                       "shipped_before_vs_now": cmp, "same_maps": same, "loadavg": load}, f, indent=1)


if __name__ == "__main__":
    main()
