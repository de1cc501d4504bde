"""Benchmark: build a dataset and print its wall time, CPU time and size.

The reference multi-scene recipe (the default; issue "Many worlds"): the crossroad and the 12
generated training scenes, 3 held-out validation and 3 held-out test scenes
(scenarios/reference/), x 3 VTDs, every 50th snapshot (30 per scene and VTD, 1,710
snapshots, 30,780 samples):

    .venv/bin/python benchmarks/bench_dataset.py --out data-ref [--every 50] [--workers 2] [--ray [ADDRESS]]

The paper-size single-scene crossroad (3 VTDs x 1500 snapshots x 18 links):

    .venv/bin/python benchmarks/bench_dataset.py --crossroad --out data

It builds into --out (resuming whatever is there: delete it for a cold run), and writes
OUT/build_benchmark.json. Wall time depends on what else the machine runs, so it also
prints the CPU time of the build (its worker processes) and the load average: on a
shared machine, CPU seconds / cores is the wall time an idle machine would need.
"""

import argparse
import json
import os
import platform
import resource
import time
from pathlib import Path

REF = Path(__file__).resolve().parents[1] / "scenarios" / "reference"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("data-ref"))
    ap.add_argument("--crossroad", action="store_true", help="the single-scene paper-size crossroad instead")
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--vtd", default="high,medium,low")
    ap.add_argument("--ray", nargs="?", const="local", default=None)
    args = ap.parse_args()
    from somv2v.world.dataset import BuildConfig, build_dataset, build_scenes, scene_list
    from somv2v.world.scenario import load_scenario

    vtds = args.vtd.split(",")
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    if args.crossroad:
        sc = load_scenario(None)
        r = build_dataset(args.out, sc, vtds, list(range(1, sc.snapshots + 1))[::args.every if args.every > 1 else 1],
                          BuildConfig(), workers=args.workers, ray_address=args.ray)
        r["scenes"] = 1
    else:
        scenes = scene_list({"train": [Path(__file__).resolve().parents[1] / "somv2v/data/crossroad.yaml"]
                             + sorted((REF / "train").glob("*.yaml")),
                             "val": sorted((REF / "val").glob("*.yaml")), "test": sorted((REF / "test").glob("*.yaml"))})
        cfg = BuildConfig(split_block=150, split_guard=0)
        r = build_scenes(args.out, scenes, vtds, args.every, cfg, workers=args.workers, ray_address=args.ray)
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = ru.ru_utime + ru.ru_stime
    r.update(wall_s=time.perf_counter() - t0, cpu_s=cpu, load_start=load0, load_end=os.getloadavg(),
             machine=f"{platform.machine()}, {os.cpu_count()} cores", every=args.every, vtds=vtds)
    print(f"{r['samples']} samples from {r['scenes']} scenes x {len(vtds)} VTDs, {r['built']} snapshots built: "
          f"wall {r['wall_s'] / 60:.1f} min, CPU {cpu / 60:.1f} min (= {cpu / 60 / os.cpu_count():.1f} min on "
          f"{os.cpu_count()} idle cores), {r['bytes'] / 2**20:.0f} MiB; load average {load0[0]:.1f} -> "
          f"{r['load_end'][0]:.1f} ({r['machine']})")
    (args.out / "build_benchmark.json").write_text(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
