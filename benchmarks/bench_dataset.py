"""Benchmark: build the full paper-size ScaR dataset and print its wall time and size.

3 VTDs x 1500 snapshots x 18 links = 81,000 samples (goal: under 90 minutes on 2 cores).

    .venv/bin/python benchmarks/bench_dataset.py --out data [--workers 2]

It builds into --out (resuming whatever is already there: delete it for a cold run) and
prints one line per VTD and a total, and writes them to OUT/build_benchmark.json.
"""

import argparse
import json
import platform
import time
from pathlib import Path

from somv2v.world.dataset import BuildConfig, build_dataset
from somv2v.world.scenario import load_scenario


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("data"))
    ap.add_argument("--scenario", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--vtd", default="high,medium,low")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    snaps = list(range(1, sc.snapshots + 1))
    rows = []
    t0 = time.perf_counter()
    for vtd in args.vtd.split(","):
        r = build_dataset(args.out, sc, [vtd], snaps, BuildConfig(), workers=args.workers)
        r["vtd"] = vtd
        rows.append(r)
        print(f"{vtd:>6}: {r['samples']} samples, {r['built']} snapshots built, "
              f"{r['wall_s'] / 60:.1f} min, {r['bytes'] / 2**20:.0f} MiB", flush=True)
    total = {"wall_s": time.perf_counter() - t0, "bytes": sum(r["bytes"] for r in rows),
             "samples": sum(r["samples"] for r in rows), "built": sum(r["built"] for r in rows),
             "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores", "per_vtd": rows}
    print(f" total: {total['samples']} samples, {total['built']} snapshots built, "
          f"{total['wall_s'] / 60:.1f} min, {total['bytes'] / 2**20:.0f} MiB ({total['machine']})")
    (args.out / "build_benchmark.json").write_text(json.dumps(total, indent=1))


if __name__ == "__main__":
    main()
