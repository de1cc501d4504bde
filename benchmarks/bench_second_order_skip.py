"""Benchmark: the second-order march (``specular._second_order``, the ``specular2`` layer) with and
without its empty-space skip (``somv2v/scar/grid_skip.py``; issue 13).

    .venv/bin/python benchmarks/bench_second_order_skip.py [--snapshots 400 900] [--repeats 7]

On real simulated LiDAR frames of the shipped crossroad (high VTD, all pairs of its vehicles, the VR's
80 x 80 grid as the live node makes it), one thread, the two interleaved repeat by repeat so that
background load hits both alike: the median ms a pair of the march that skips the steps its
chessboard-distance map rules out (the map's cost included) against the plain march (an all-zero map),
their ratio, and a check that the residuals are equal bit for bit.
"""
import argparse
import itertools
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def pairs(snapshots, g):
    from nodes.lidar_sim import Sim, to_msg
    from somv2v.scar import specular
    from somv2v.scar.features import FeatureConfig, VehicleCloud, link_features
    cfg, sim, out = FeatureConfig(), Sim(vtd="high"), []
    for snap in snapshots:
        scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(snap)}
        clouds = {v: VehicleCloud.from_scan(s.points, s.pose, cfg) for v, s in scans.items()}
        for a, b in itertools.combinations(sorted(scans), 2):
            ta, tb = scans[a].pose[:3], scans[b].pose[:3]
            f = link_features(clouds[a], clouds[b], ta, tb, cfg, ())
            grid = [np.ascontiguousarray(np.nan_to_num(np.asarray(v, np.float64)).reshape(g, g))
                    for v in specular.surface_stats(f.valid_points, f.box, g)]
            out.append((grid, np.asarray(f.box, np.float64), ta, tb))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshots", type=int, nargs="+", default=[400, 900])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    from somv2v.scar import features_kernel, specular as sp
    if not (features_kernel.warm_up() and sp.warm_up()):
        raise SystemExit("numba is not installed: the compiled march cannot be timed")
    g = 80
    cases = pairs(args.snapshots, g)
    times, res = {"skip": [], "plain": []}, {}
    for _ in range(args.repeats):
        for kind in times:
            t, outs = time.perf_counter(), []
            for grid, box, ta, tb in cases:
                out = np.ones((g, g))
                skip = sp._chessboard(grid[0] >= sp.MIN_POINTS) if kind == "skip" else np.zeros((g, g), np.int64)
                sp._second_order(*grid, box, ta[0], ta[1], tb[0], tb[1], sp.SECOND_ORDER_HITS, float(sp.MIN_POINTS),
                                 out, skip)
                outs.append(out)
            times[kind].append(time.perf_counter() - t)
            res[kind] = outs
    same = all(np.array_equal(a, b) for a, b in zip(res["skip"], res["plain"]))
    med = {k: float(np.median(v)) * 1e3 / len(cases) for k, v in times.items()}
    print(f"{len(cases)} pairs ({args.snapshots}), {args.repeats} repeats, load average {os.getloadavg()[0]:.1f}")
    for k, v in med.items():
        print(f"  second-order march, {k:5s}  {v:.3f} ms a pair")
    print(f"  ratio skip / plain {med['skip'] / med['plain']:.2f}; residuals equal bit for bit: {same}")
    if not same:
        raise SystemExit("the skipping march gave other residuals than the plain one")


if __name__ == "__main__":
    main()
