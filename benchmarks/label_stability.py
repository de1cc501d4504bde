"""Is the scatterer label a property of the scene or of the ray tracer's sampling?

For sampled snapshots, trace the scene again three ways (the dataset's own settings; another
ray seed; 4x the rays) and compare the labels each scatterer definition gives, with the
ScaR metrics (P_cla, P_reg of run B's label as a "prediction" of run A's). A label that the
ray tracer cannot reproduce cannot be learned from LiDAR either. Also checks that the
dataset's stored labels (written by `somv2v dataset relabel` or a build) equal the labels
from the full, untruncated path list.

    .venv/bin/python benchmarks/label_stability.py --data data --vtd high,low --snapshots 8
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data")
    ap.add_argument("--vtd", default="high,low")
    ap.add_argument("--snapshots", type=int, default=8, help="evenly spaced snapshots per VTD")
    ap.add_argument("--json", default="docs/scar/label_stability.json")
    args = ap.parse_args()
    from tqdm import tqdm

    from somv2v.scar.features import FeatureConfig, scatterer_label
    from somv2v.scar.metrics import scar_metrics
    from somv2v.world.dataset import BuildConfig, SnapshotBuilder, load_shard, read_manifest, shard_name
    from somv2v.world.relabel import truncation_may_hide
    from somv2v.world.scatterers import SCATTERER_PATHS, scatterers_from_paths
    from somv2v.world.scenario import load_scenario

    root = Path(args.data)
    runs = {"dataset": {}, "seed+1": {"rt_seed": 1}, "4x rays": {"samples_factor": 4}}
    report = {"runs": {}, "agreement": {}, "stored_vs_full": {}}
    for vtd in [v for v in args.vtd.split(",") if v]:
        man = read_manifest(root, vtd)
        c = man["config"]
        base = BuildConfig(rt_max_depth=c["rt_max_depth"], rt_samples_per_src=c["rt_samples_per_src"],
                           rt_seed=c["rt_seed"], scat_max_paths=c["scat_max_paths"],
                           scat_dynamic_range_db=c["scat_dynamic_range_db"])
        fcfg = FeatureConfig(**c["features"])
        ground = man["objects"].index("ground")
        snaps = np.linspace(1, man["snapshots"], args.snapshots + 2).round().astype(int)[1:-1].tolist()
        sc = load_scenario(man["scenario"])
        labels = {r: {w: [] for w in SCATTERER_PATHS} for r in runs}
        boxes, stored, flagged = [], [], 0
        for name, change in runs.items():
            cfg = dataclasses.replace(base, rt_seed=base.rt_seed + change.get("rt_seed", 0),
                                      rt_samples_per_src=base.rt_samples_per_src * change.get("samples_factor", 1))
            b = SnapshotBuilder(sc, vtd, cfg)
            t0 = time.perf_counter()
            for s in tqdm(snaps, desc=f"{vtd} {name}", unit="snap"):
                z = load_shard(root / vtd / shard_name(s))
                paths = b.rt.solve(s)
                for i, ln in enumerate(sc.links):
                    box, tx, rx = (z[k][i].astype(np.float64) for k in ("boxes", "tx_pos", "rx_pos"))
                    for w in SCATTERER_PATHS:
                        pts = scatterers_from_paths(paths[ln.name], ground, cfg.scat_max_paths,
                                                    cfg.scat_dynamic_range_db, which=w)
                        labels[name][w].append(scatterer_label(pts, box, tx, rx, fcfg)[0])
                    if name == "dataset":
                        boxes.append(box)
                        stored.append(z["labels"][i])
                        flagged += int(truncation_may_hide(paths[ln.name].power, c["store_paths"],
                                                           c["scat_dynamic_range_db"]))
            report["runs"][f"{vtd} {name}"] = {"rt_seed": cfg.rt_seed, "samples_per_src": cfg.rt_samples_per_src,
                                               "seconds": time.perf_counter() - t0}
        boxes = np.stack(boxes)
        for w in SCATTERER_PATHS:
            ref = np.stack(labels["dataset"][w])
            for name in runs:
                if name == "dataset":
                    continue
                m = scar_metrics(np.stack(labels[name][w]), ref, boxes)
                report["agreement"][f"{vtd} {w} {name}"] = {"p_cla": m["p_cla"], "p_reg": m["p_reg"],
                                                            "label_nonzero_fraction": m["label_nonzero_fraction"]}
                print(f"[{vtd}] {w:8s} label, {name:8s} vs dataset run: P_cla {m['p_cla']:.3f}  P_reg {m['p_reg']:.3f}"
                      f"  (non-zero cells {100 * m['label_nonzero_fraction']:.1f} %)")
        which = man["config"].get("scat_paths", "all")
        full = np.stack(labels["dataset"][which])
        diff = float(np.abs(np.stack(stored) - full).max())
        report["stored_vs_full"][vtd] = {"label_paths": which, "max_abs_diff": diff, "links": len(stored),
                                         "links_with_128_paths_inside_range": flagged}
        print(f"[{vtd}] stored '{which}' labels vs labels from all paths: max |diff| {diff:.3g} over {len(stored)} links "
              f"({flagged} of them had their 128 stored paths all inside the 40 dB range)")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
