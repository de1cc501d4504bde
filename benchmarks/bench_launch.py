"""Benchmark: a launch file as a user runs it (the simulator included), measured from outside.

    .venv/bin/python benchmarks/bench_launch.py                       # the default launch, 3 runs of 30 s
    .venv/bin/python benchmarks/bench_launch.py --launch launch/crossroad_72.yaml --runs 1
    .venv/bin/python benchmarks/bench_launch.py --seconds 20 scar.workers:=2   # launch overrides

Each run starts `somv2v launch FILE` on a private master port, waits until every link delivers at
10 Hz, then listens for --seconds as an independent subscriber (runtime.linkwatch: the
/links/*/channel topics): end-to-end latency (first source scan published -> ChannelState
received here) p50 / p90 / p99 / max, the slowest link's rate, frames lost (holes in the stamps),
and each node's CPU per frame from /proc (lidar_sim's is its cost per sweep of all its vehicles).
The summary line is the median over the runs (issue 13: "the default launch, from an external
subscriber: p99 <= 40 ms").
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from runtime.bench import percentiles  # noqa: E402
from runtime.graph import free_port, node_cpu_seconds, stop_process  # noqa: E402
from runtime.launch_file import load_launch, resolve  # noqa: E402
from runtime.linkwatch import LinkWatcher, lost_frames  # noqa: E402


def graph_links(launch, overrides) -> list[str]:
    """The links the launch's channel nodes serve (after sharding), in scenario order."""
    from runtime.sharding import resolve_links
    spec = resolve(load_launch(launch), list(overrides))
    out = []
    for n in spec.nodes:
        if n.node == "channel":
            out += resolve_links(n.params.get("links", "all"), n.params.get("scenario"))
    return out


def one_run(launch, overrides, seconds, log_path) -> dict:
    uri = f"tcp://127.0.0.1:{free_port()}"
    env = dict(os.environ, SOMV2V_MASTER_URI=uri)
    links = graph_links(launch, overrides)
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", launch, *overrides], env=env,
                                stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        try:
            with LinkWatcher(links, uri) as w:
                if not w.wait_steady(time.monotonic(), 180):
                    raise SystemExit(f"the pipeline did not reach 10 Hz on every link; see {log_path}")
                time.sleep(2.0)                        # past the start (first ONNX run, first clustering)
                t0, c0 = time.monotonic(), node_cpu_seconds(uri)
                time.sleep(seconds)
                t1, c1 = time.monotonic(), node_cpu_seconds(uri)
                lat = percentiles(w.latencies(t0, t1))
                rates = w.rates(t0, t1)
                lost = sum(lost_frames(list(w.arrivals[l]), t0, t1) for l in links)
        finally:
            stop_process(proc, 10)
    frames = seconds * 10
    return {"links": len(links), "latency_ms": lat, "min_hz": min(rates.values()), "lost": lost,
            "cpu_ms_per_frame": {k: (c1[k] - c0[k]) * 1e3 / frames for k in c1 if k in c0 and not k.startswith("_")}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--launch", default=str(ROOT / "launch" / "crossroad.yaml"))
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", default=None)
    ap.add_argument("overrides", nargs="*", help="launch overrides, e.g. scar.workers:=2")
    a = ap.parse_args(argv)
    runs = []
    for i in range(a.runs):
        r = one_run(a.launch, a.overrides, a.seconds, f"/tmp/bench_launch_{i}.log")
        runs.append(r)
        lat = r["latency_ms"]
        cpu = ", ".join(f"{k} {v:.1f}" for k, v in sorted(r["cpu_ms_per_frame"].items()))
        print(f"run {i + 1}: {r['links']} links, end-to-end p50 {lat['p50']:.1f} p90 {lat['p90']:.1f} "
              f"p99 {lat['p99']:.1f} max {lat['max']:.1f} ms, slowest link {r['min_hz']:.1f} Hz, lost {r['lost']}; "
              f"CPU ms per frame: {cpu} (total {sum(r['cpu_ms_per_frame'].values()):.1f} of 200)", flush=True)
    med = {k: statistics.median(r["latency_ms"][k] for r in runs) for k in ("p50", "p90", "p99", "max")}
    sim = statistics.median(r["cpu_ms_per_frame"].get("lidar_sim", float("nan")) for r in runs)
    print(f"median of {len(runs)} run(s), load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: "
          f"end-to-end p50 {med['p50']:.1f} p90 {med['p90']:.1f} p99 {med['p99']:.1f} max {med['max']:.1f} ms; "
          f"lost {[r['lost'] for r in runs]}; lidar_sim {sim:.1f} ms CPU per sweep")
    if a.json:
        Path(a.json).write_text(json.dumps({"runs": runs, "median_ms": med, "lidar_sim_ms_per_sweep": sim}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
