"""Latency benchmark of the full graph (separate processes) for 1, 6 and 18 links.

For each link count: start scar + channel nodes, connect a client, replay a LiDAR bag at
1x, collect every ChannelState; report per-stage and end-to-end latency percentiles and
lost messages. Stages (ms, from the messages' own stamps and timings):
  scar.wait      first scan published -> scar starts the frame (transport, pairing, queue)
  scar.features  feature extraction of one unordered link pair (wall time of the frame / pairs)
  scar.features_frame  feature extraction of the whole frame (all pairs, 2 threads)
  scar.infer     one batched ONNX Runtime inference for the whole frame
  scar.total     scar's work for the frame
  channel.wait   ScattererMap published -> channel model starts it (transport + queue behind other links)
  channel.model  the channel model of one link
  delivery       ChannelState published -> client received it
  end_to_end     first scan published -> client received the ChannelState
"""
from __future__ import annotations

import math
from pathlib import Path

STAGES = [("scar.wait", "scar.wait"), ("scar.features", "scar.features"),
          ("scar.feat_frame", "scar.features_frame"), ("scar.infer", "scar.infer_batch"),
          ("scar.total", "scar.total"), ("channel.wait", "channel.wait"), ("channel.model", "channel.model")]


def percentiles(values) -> dict:
    v = sorted(values)
    if not v:
        return {"p50": math.nan, "p90": math.nan, "p99": math.nan, "max": math.nan}

    def q(p):  # nearest-rank percentile
        return v[min(len(v) - 1, max(0, math.ceil(p / 100 * len(v)) - 1))]
    return {"p50": q(50), "p90": q(90), "p99": q(99), "max": v[-1]}


def summarize(received, n_links: int, n_frames: int) -> dict:
    rows = {}
    for label, key in STAGES:
        rows[label] = percentiles([r.timings_ms[key] for r in received if key in r.timings_ms])
    rows["delivery"] = percentiles([r.delivery_ms for r in received])
    rows["end_to_end"] = percentiles([r.latency_ms for r in received])
    expected = n_links * n_frames
    unique = {(r.link, r.stamp_ns) for r in received}
    return {"links": n_links, "expected": expected, "received": len(unique), "lost": expected - len(unique),
            "stages": rows}


def format_table(result: dict) -> str:
    lines = [f"{result['links']} link(s): {result['received']}/{result['expected']} ChannelStates, "
             f"{result['lost']} lost",
             f"  {'stage':<14} {'p50':>8} {'p90':>8} {'p99':>8} {'max':>8}  (ms)"]
    for stage, p in result["stages"].items():
        lines.append(f"  {stage:<14} " + " ".join(f"{p[k]:>8.1f}" for k in ("p50", "p90", "p99", "max")))
    cpu = result.get("cpu_ms_per_frame")
    if cpu:
        lines.append("  CPU per frame: " + ", ".join(f"{k} {v:.1f} ms" for k, v in sorted(cpu.items()))
                     + f" (total {sum(cpu.values()):.1f} ms of 200 ms on 2 cores)")
    return "\n".join(lines)


def ensure_bag(path, seconds) -> Path:
    from .bag import bag_info
    from nodes.lidar_sim import simulate_to_bag
    p = Path(path)
    if p.is_file():
        try:
            if bag_info(p)["duration_s"] >= seconds - 0.15:
                return p
        except Exception:
            pass
    print(f"simulating {seconds:g} s of LiDAR scans into {p} ...", flush=True)
    simulate_to_bag(p, seconds=seconds)
    return p




def run_bench(link_counts=(1, 6, 18), seconds=5.0, bag=None, model=None, channel_procs=2, out=print):
    from .bag import bag_info
    from .client import all_link_names
    from .graph import GraphRun
    bag = ensure_bag(bag or "bags/bench_crossroad.mcap", seconds)
    frames = int(round(min(seconds, bag_info(bag)["duration_s"] + 0.1) * 10))
    from nodes.scar_model import load_model
    load_model(model)  # a missing or unfit model stops here with its name, before any process starts
    names = all_link_names()
    results = []
    for n in link_counts:
        links = names[:n]
        with GraphRun(links, model=model, channel_procs=channel_procs) as g:
            g.wait_ready()
            cpu0 = g.cpu_seconds()
            rp = g.replay(bag)
            rec = g.collect(rp)
            cpu1 = g.cpu_seconds()
            rp.wait(5)
        res = summarize(rec, n, frames)
        # CPU per frame of each node: independent of how busy the machine is (2 cores = 200 ms per 100 ms frame)
        res["cpu_ms_per_frame"] = {k: (cpu1[k] - cpu0[k]) * 1e3 / frames for k in cpu1
                                   if k in cpu0 and not k.startswith("_")}
        results.append(res)
        out(format_table(res))
    return results
