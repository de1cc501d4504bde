"""Which scatterer label is stable, complete and visible? (issue "Many worlds", item 2)

For sampled snapshots of one or more scenarios (no dataset needed), trace each scene three
ways per ray-tracing depth: the dataset's settings, another ray seed, and 4x the rays. For
every label definition it then reports:

- stability: P_reg of run B's label used as a "prediction" of run A's label (seed+1 and
  4x rays), the ScaR metric itself (goal >= 0.95);
- completeness: the share of the ray-traced non-LoS power (all paths, not only the stored
  ones) carried by the label's paths, and that share with the specular ground reflection
  added (the channel model's own component) (goal >= 90 %);
- visibility: median distance from a label scatterer inside the VR to the nearest LiDAR
  point of the merged Tx+Rx cloud (goal <= 0.5 m);
- scatterers per link (inside the VR) and the ray-tracing cost per snapshot.

    .venv/bin/python benchmarks/label_options.py --scenario somv2v/data/crossroad.yaml \
        scenarios/reference/test_tjunction_s1003.yaml --vtd high,low --snapshots 4 \
        --json docs/world/label_options.json
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

OPTIONS = {  # name: (ray-tracing depth, which paths give scatterers)
    "specular d2": (2, "specular"),
    "specular d3": (3, "specular"),
    "specular+diffuse d2": (2, "specular+diffuse"),
    "specular+diffuse d3": (3, "specular+diffuse"),
}
RUNS = {"base": (0, 1), "seed+1": (1, 1), "4x rays": (0, 4)}  # name: (seed offset, ray factor)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", nargs="+", default=[None], help="scenario files (default: the crossroad)")
    ap.add_argument("--vtd", default="high,low")
    ap.add_argument("--snapshots", type=int, default=4, help="evenly spaced snapshots per scenario and VTD")
    ap.add_argument("--options", default=",".join(OPTIONS), help="comma list of label options")
    ap.add_argument("--json", default="docs/world/label_options.json")
    ap.add_argument("--png", default="docs/figures/world/label_options.png")
    ap.add_argument("--plot-only", action="store_true", help="redraw the PNG from an existing --json")
    args = ap.parse_args()
    if args.plot_only:
        plot(json.loads(Path(args.json).read_text()), Path(args.png))
        return
    from scipy.spatial import cKDTree
    from tqdm import tqdm

    from somv2v.scar.features import extract_features, in_vr, scatterer_label
    from somv2v.scar.metrics import scar_metrics
    from somv2v.world.dataset import BuildConfig
    from somv2v.world.lidar import LidarSimulator, sensor_to_world
    from somv2v.world.raytrace import RayTracer, RTConfig
    from somv2v.world.scatterers import label_power_share, scatterers_from_paths
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scene import World

    base = BuildConfig()
    opts = [o for o in args.options.split(",") if o]
    depths = sorted({OPTIONS[o][0] for o in opts})
    lab = {o: {r: [] for r in RUNS} for o in opts}
    share = {o: [] for o in opts}
    share_g = {o: [] for o in opts}
    dist = {o: [] for o in opts}
    nscat = {o: [] for o in opts}
    cost = {d: {r: [] for r in RUNS} for d in depths}
    boxes = []
    for spath in args.scenario:
        sc = load_scenario(spath)
        for vtd in [v for v in args.vtd.split(",") if v]:
            world = World(sc, vtd)
            ground = world.object_index["ground"]
            sim = LidarSimulator(world, base.lidar, seed=base.lidar_seed)
            snaps = np.linspace(1, sc.snapshots, args.snapshots + 2).round().astype(int)[1:-1].tolist()
            geo = {}  # snapshot -> per link (box, tx, rx, kd-tree of the merged cloud)
            for s in snaps:
                clouds = {n: sensor_to_world(sc_.points, sc_.pose)
                          for n in sc.link_vehicles() for sc_ in [sim.scan(n, s)]}
                geo[s] = []
                for ln in sc.links:
                    tx, rx = world.vehicles[ln.tx].mount_world(s), world.vehicles[ln.rx].mount_world(s)
                    f = extract_features(clouds[ln.tx], clouds[ln.rx], tx, rx, base.features)
                    geo[s].append((f.box, tx, rx, cKDTree(np.concatenate([clouds[ln.tx], clouds[ln.rx]]))))
                    boxes.append(f.box)
            for depth in depths:
                for rname, (dseed, fac) in RUNS.items():
                    rt = RayTracer(world, RTConfig(max_depth=depth, samples_per_src=base.rt_samples_per_src * fac,
                                                   seed=base.rt_seed + dseed))
                    for s in tqdm(snaps, desc=f"{sc.name} {vtd} d{depth} {rname}", unit="snap"):
                        t0 = time.perf_counter()
                        paths = rt.solve(s)
                        cost[depth][rname].append(time.perf_counter() - t0)
                        for o in opts:
                            if OPTIONS[o][0] != depth:
                                continue
                            which = OPTIONS[o][1]
                            for li, ln in enumerate(sc.links):
                                box, tx, rx, tree = geo[s][li]
                                lp = paths[ln.name]
                                pts = scatterers_from_paths(lp, ground, base.scat_max_paths,
                                                            base.scat_dynamic_range_db, which=which)
                                lab[o][rname].append(scatterer_label(pts, box, tx, rx, base.features)[0])
                                if rname == "base":
                                    sh = label_power_share(lp, ground, base.scat_max_paths,
                                                           base.scat_dynamic_range_db, which)
                                    share[o].append(sh["label"])
                                    share_g[o].append(sh["with_ground"])
                                    inside = pts[in_vr(pts, tx, rx, base.features)] if len(pts) else pts
                                    nscat[o].append(len(inside))
                                    if len(inside):
                                        dist[o].append(tree.query(inside)[0])
                    rt.close()
    boxes_all = np.stack(boxes)
    report = {"scenarios": [str(s) for s in args.scenario], "vtd": args.vtd, "snapshots_per_vtd": args.snapshots,
              "rt_samples_per_src": base.rt_samples_per_src, "options": {}}
    print(f"{'option':22s} {'P_reg seed+1':>12s} {'P_reg 4x':>9s} {'power':>7s} {'+ground':>8s} "
          f"{'med dist':>9s} {'scat/link':>9s} {'RT s/snap':>9s}")
    for o in opts:
        depth = OPTIONS[o][0]
        ref = np.stack(lab[o]["base"])
        agree = {r: scar_metrics(np.stack(lab[o][r]), ref, boxes_all)["p_reg"] for r in RUNS if r != "base"}
        d = np.concatenate(dist[o]) if dist[o] else np.array([np.nan])
        row = {"rt_depth": depth, "paths": OPTIONS[o][1], "stability_p_reg": agree,
               "power_share_mean": float(np.nanmean(share[o])), "power_share_with_ground_mean": float(np.nanmean(share_g[o])),
               "power_share_median": float(np.nanmedian(share[o])),
               "alignment_median_m": float(np.median(d)), "alignment_within_1m": float((d < 1).mean()),
               "scatterers_per_link_mean": float(np.mean(nscat[o])), "scatterers_per_link_median": float(np.median(nscat[o])),
               "rt_seconds_per_snapshot": {r: float(np.median(cost[depth][r])) for r in RUNS}}
        report["options"][o] = row
        print(f"{o:22s} {agree['seed+1']:12.3f} {agree['4x rays']:9.3f} {100 * row['power_share_mean']:6.1f}% "
              f"{100 * row['power_share_with_ground_mean']:7.1f}% {row['alignment_median_m']:8.2f}m "
              f"{row['scatterers_per_link_mean']:9.1f} {row['rt_seconds_per_snapshot']['base']:9.2f}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1))
    plot(report, Path(args.png))
    print(f"wrote {args.json} and {args.png}")


def plot(report: dict, out: Path) -> None:
    """Four panels, one bar per option, each with its goal line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(report["options"])
    rows = [report["options"][n] for n in names]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8))
    x = np.arange(len(names))
    ax = axes[0]
    ax.bar(x - 0.2, [r["stability_p_reg"]["seed+1"] for r in rows], 0.4, label="another ray seed")
    ax.bar(x + 0.2, [r["stability_p_reg"]["4x rays"] for r in rows], 0.4, label="4x rays")
    ax.axhline(0.95, color="k", ls="--", lw=0.8)
    ax.set_title("stability: P_reg label vs label (goal 0.95)", fontsize=9)
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7, loc="lower left")
    ax = axes[1]
    ax.bar(x - 0.2, [100 * r["power_share_mean"] for r in rows], 0.4, label="label paths")
    ax.bar(x + 0.2, [100 * r["power_share_with_ground_mean"] for r in rows], 0.4, label="+ ground reflection")
    ax.axhline(90, color="k", ls="--", lw=0.8)
    ax.set_title("completeness: % of non-LoS power (goal 90)", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    ax = axes[2]
    ax.bar(x, [r["alignment_median_m"] for r in rows], 0.6)
    ax.axhline(0.5, color="k", ls="--", lw=0.8)
    ax.set_title("visibility: median distance to LiDAR (m, goal 0.5)", fontsize=9)
    ax = axes[3]
    ax.bar(x - 0.2, [r["scatterers_per_link_mean"] for r in rows], 0.4, label="scatterers / link")
    ax2 = ax.twinx()
    ax2.bar(x + 0.2, [r["rt_seconds_per_snapshot"]["base"] for r in rows], 0.4, color="C1", label="RT s / snapshot")
    ax.set_title("density and cost", fontsize=9)
    ax.set_ylabel("scatterers per link", fontsize=8)
    ax2.set_ylabel("ray tracing, s per snapshot", fontsize=8, color="C1")
    for a in list(axes):
        a.set_xticks(x)
        a.set_xticklabels(names, rotation=20, fontsize=7, ha="right")
    fig.suptitle(f"Label options on {', '.join(Path(s).stem for s in report['scenarios'])} "
                 f"({report['vtd']} VTD, {report['snapshots_per_vtd']} snapshots each)", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
