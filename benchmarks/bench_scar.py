"""Benchmark: ScaR inference time on ONNX Runtime per link and for 18 links at once,
for the paper configuration and each real-time variant, in one run.

    .venv/bin/python benchmarks/bench_scar.py [--threads 2] [--repeats 30] [--json out.json]

Each variant is exported to ONNX (weights do not change the cost; where a trained model is
given with --model NAME=PATH, that file is timed instead). Times are medians over
--repeats runs after warm-up; the variants are interleaved run by run, so background load
hits all of them alike. Needs torch (the `train` extra) for the export.
"""

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--variants", default="paper,w4,w8,w4-d10,w8-d10,w8-d10-skip")
    ap.add_argument("--model", action="append", default=[], help="NAME=PATH: time this ONNX file as NAME")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from somv2v.scar.infer import ScarModel
    from somv2v.scar.segnet import build, count_macs, n_params

    given = dict(m.split("=", 1) for m in args.model)
    tmp = Path(tempfile.mkdtemp(prefix="somv2v-bench-"))
    models, info = {}, {}
    for v in args.variants.split(","):
        net = build(v)
        info[v] = {"params_M": n_params(net) / 1e6, "gmac_per_link": count_macs(net) / 1e9}
        path = Path(given.get(v, "")) if v in given else tmp / f"{v}.onnx"
        if v not in given:
            from somv2v.scar.export import export_onnx
            export_onnx(net, path)
        info[v]["onnx_MiB"] = path.stat().st_size / 2**20
        models[v] = ScarModel.load(path, threads=args.threads)
    rng = np.random.default_rng(0)
    x18 = (rng.random((18, 3, 80, 80)) * np.array([50.0, 8.0, 100.0])[None, :, None, None]).astype(np.float32)
    b18 = np.tile([0.0, 0.0, 50.0, 50.0], (18, 1))  # count models divide by the cell area
    times = {v: {1: [], 18: []} for v in models}
    for v, m in models.items():  # warm-up
        for _ in range(3):
            m.predict(x18[:1], b18[:1])
            m.predict(x18, b18)
    for _ in range(args.repeats):
        for v, m in models.items():
            for b in (1, 18):
                t = time.perf_counter()
                m.predict(x18[:b], b18[:b])
                times[v][b].append(time.perf_counter() - t)
    load = os.getloadavg()[0]
    print(f"ScaR inference, ONNX Runtime CPU, {args.threads} threads, median of {args.repeats} "
          f"(load average {load:.1f} on {os.cpu_count()} cores)")
    print(f"{'variant':<9}{'params':>9}{'GMAC/link':>11}{'ONNX':>9}{'1 link':>10}{'18 links':>10}{'p90 18':>9}")
    rows = {}
    for v in models:
        t1, t18 = np.median(times[v][1]) * 1e3, np.median(times[v][18]) * 1e3
        p90 = np.percentile(times[v][18], 90) * 1e3
        rows[v] = dict(info[v], ms_1_link=t1, ms_18_links=t18, ms_18_links_p90=p90)
        print(f"{v:<9}{info[v]['params_M']:8.2f}M{info[v]['gmac_per_link']:11.3f}{info[v]['onnx_MiB']:7.1f}MB"
              f"{t1:8.1f}ms{t18:8.1f}ms{p90:7.1f}ms")
    if args.json:
        Path(args.json).write_text(json.dumps({"threads": args.threads, "load": load, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
