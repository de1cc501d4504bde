"""Benchmark: the cost of the ray layers' launch and of ``sbr_wide``'s inputs, before and after issue 13's cuts.

    .venv/bin/python benchmarks/bench_wide_layer.py [--snapshots 1 400 1200] [--repeats 7] [--json F] [--sweep]

On real simulated LiDAR frames of the shipped crossroad (high VTD, the 9 unordered pairs of its 18
links, the live node's clouds), one thread, interleaved repeat by repeat so that background load hits
all alike; medians of the per-frame sums (ms per frame of 9 pairs) and their ratios:

- ``sbr_wide`` inputs: the whole clouds masked, gathered and cast, then the heights and the surface
  statistics of every cell (``raylaunch.sbr_wide_layer_gathered``'s path) against one compiled pass per
  cloud (``_wide_sums``) and the statistics of the cells the launch reads (``surface_cells``);
- the launches from Tx and from Rx on the VR's grid (the default model's ``sbr``) and on the wide grid,
  with the whole march of the last segment (``full_march``) against the march stopped past the receiver;
- the whole ``sbr_wide`` layer by each path (the gathered one uses the cut launch too).

The outputs are checked equal (bit for bit) before anything is timed.

``--sweep``: instead, what the wide launches cost (both antennas, the cut march) with 1440 or 720 rays
over a margin of half or a quarter of the box (``raylaunch.wide_box``), on the same pairs: what a
cheaper wide layer would save (``sbr_wide_fast`` is 720 rays over a quarter).
"""
import argparse
import json
import os
import time

import numpy as np


def frames(snapshots):
    """([(scans, clouds) per snapshot], config, the shipped launch's unordered link pairs)."""
    from nodes.lidar_sim import Sim, to_msg
    from nodes.scar import select_links
    from somv2v.scar.features import FeatureConfig, VehicleCloud
    sim, cfg = Sim(vtd="high"), FeatureConfig()
    out = []
    for snap in snapshots:
        scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(snap)}
        out.append((scans, {v: VehicleCloud.from_scan(s.points, s.pose, cfg) for v, s in scans.items()}))
    return out, cfg, sorted({tuple(sorted((t, r))) for _, t, r in select_links(sim.scenario, "all")})


def launches(inp, box, ta, tb, full, n_rays=None):
    """Both launches of a pair (from Tx, from Rx): [(misses, keys)] (``raylaunch.launch``)."""
    from somv2v.scar import raylaunch as rl
    return [rl.launch(inp, box, s, e, full_march=full, n_rays=n_rays or rl.SBR_RAYS) for s, e in ((ta, tb), (tb, ta))]


def wide_inputs_gathered(around, bw, big):
    from somv2v.scar import raylaunch as rl
    return rl._point_surfaces(rl.gathered_wide_points(around, bw), bw, big)


def wide_inputs_in_place(around, bw, big):
    from somv2v.scar import raylaunch as rl
    sums = np.zeros((6, big * big))
    top, bottom = np.full(big * big, -np.inf), np.full(big * big, np.inf)
    for c in around:
        rl._wide_sums(np.ascontiguousarray(c), bw, big, *sums, top, bottom)
    return rl.surface_cells(*sums), top, bottom


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshots", type=int, nargs="+", default=[1, 400, 1200])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default=None)
    ap.add_argument("--sweep", action="store_true", help="the wide launches' cost by ray count and margin")
    args = ap.parse_args()
    from somv2v.scar import raylaunch as rl
    from somv2v.scar.features import link_features
    if not rl.warm_up():
        raise SystemExit("bench_wide_layer: this benchmark needs numba (the compiled launch)")
    print("load average at the start (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    fr, cfg, link_pairs = frames(args.snapshots)
    g = cfg.grid
    pairs = []
    for scans, clouds in fr:
        for a, b in link_pairs:
            ta, tb = scans[a].pose[:3], scans[b].pose[:3]
            f = link_features(clouds[a], clouds[b], ta, tb, cfg, ())
            bw, m = rl.wide_box(np.asarray(f.box, np.float32).astype(np.float64), g)
            around = (clouds[a].points, clouds[b].points)
            pairs.append(dict(ta=ta, tb=tb, box=f.box, around=around, bw=bw, big=g + 2 * m,
                              vr=rl.launch_inputs(f.valid_points, f.box, ta, tb, g),
                              wide=rl.launch_inputs(np.concatenate(around), bw, ta, tb, g + 2 * m)))
    if args.sweep:
        return sweep(pairs, cfg, len(fr), len(link_pairs), args)
    # equal outputs first
    for p in pairs:
        for k, box in (("vr", p["box"]), ("wide", p["bw"])):
            for (m0, k0), (m1, k1) in zip(launches(p[k], box, p["ta"], p["tb"], True),
                                          launches(p[k], box, p["ta"], p["tb"], False)):
                assert np.array_equal(m0, m1) and np.array_equal(k0, k1)
        x, y = wide_inputs_gathered(p["around"], p["bw"], p["big"]), wide_inputs_in_place(p["around"], p["bw"], p["big"])
        read = x[0][0] >= rl.MIN_POINTS   # the cells the launch reads (surface_cells leaves the others NaN)
        for u, v in zip((*x[0], x[1], x[2]), (*y[0], y[1], y[2])):
            assert np.array_equal(u[read], v[read])
        assert np.array_equal(rl.sbr_wide_layer(p["around"], p["box"], p["ta"], p["tb"], g),
                              rl.sbr_wide_layer_gathered(p["around"], p["box"], p["ta"], p["tb"], g))
    cases = {
        "sbr_wide inputs: gathered": lambda p: wide_inputs_gathered(p["around"], p["bw"], p["big"]),
        "sbr_wide inputs: in place": lambda p: wide_inputs_in_place(p["around"], p["bw"], p["big"]),
        "VR launches: whole march": lambda p: launches(p["vr"], p["box"], p["ta"], p["tb"], True),
        "VR launches: stopped past Rx": lambda p: launches(p["vr"], p["box"], p["ta"], p["tb"], False),
        "wide launches: whole march": lambda p: launches(p["wide"], p["bw"], p["ta"], p["tb"], True),
        "wide launches: stopped past Rx": lambda p: launches(p["wide"], p["bw"], p["ta"], p["tb"], False),
        "sbr_wide layer: gathered path": lambda p: rl.sbr_wide_layer_gathered(p["around"], p["box"], p["ta"], p["tb"], g),
        "sbr_wide layer: in place": lambda p: rl.sbr_wide_layer(p["around"], p["box"], p["ta"], p["tb"], g),
    }
    times = {k: [] for k in cases}
    n_frames = len(fr)
    for _ in range(args.repeats):
        for k, fn in cases.items():
            t0 = time.perf_counter()
            for p in pairs:
                fn(p)
            times[k].append((time.perf_counter() - t0) * 1e3 / n_frames)
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"{len(pairs)} pairs on {n_frames} frames (snapshots {args.snapshots}), 1 thread, median of {args.repeats}, "
          f"ms per frame of {len(link_pairs)} pairs; outputs equal bit for bit")
    names = list(cases)
    for before, after in zip(names[::2], names[1::2]):
        print(f"  {before:34s} {med[before]:7.2f}   {after.split(': ')[1]:18s} {med[after]:7.2f}   "
              f"ratio {med[before] / med[after]:.2f}")
    print("load average at the end (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"ms_per_frame": med, "runs": times, "snapshots": args.snapshots, "repeats": args.repeats}, fh,
                      indent=1)


def sweep(pairs, cfg, n_frames, n_pairs, args):
    from somv2v.scar import raylaunch as rl
    g = cfg.grid
    grids = {}
    for p in pairs:
        for margin in (0.5, 0.25):
            bw, m = rl.wide_box(np.asarray(p["box"], np.float32).astype(np.float64), g, margin)
            grids.setdefault(margin, []).append((p, bw, rl.launch_inputs(np.concatenate(p["around"]), bw, p["ta"],
                                                                         p["tb"], g + 2 * m)))
    cases = [(m, r) for m in (0.5, 0.25) for r in (rl.SBR_RAYS, rl.SBR_RAYS // 2)]
    times = {c: [] for c in cases}
    for _ in range(args.repeats):
        for margin, rays in cases:
            t0 = time.perf_counter()
            for p, bw, inp in grids[margin]:
                launches(inp, bw, p["ta"], p["tb"], False, rays)
            times[(margin, rays)].append((time.perf_counter() - t0) * 1e3 / n_frames)
    print(f"wide launches (both antennas), {n_pairs} pairs a frame on {n_frames} frames, 1 thread, median of "
          f"{args.repeats}, ms per frame")
    for (margin, rays), v in times.items():
        print(f"  margin {margin:4.2f} of the box, {rays:5d} rays   {np.median(v):7.2f}")
    print("load average at the end (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({f"margin {m} rays {r}": float(np.median(v)) for (m, r), v in times.items()}, fh, indent=1)


if __name__ == "__main__":
    main()
