"""Latency benchmark of the full graph (separate processes) for 1, 6, 18 and 72 links.

For each link count: start scar + channel nodes (sharded by ``workers``, runtime/sharding.py),
connect a client, replay a LiDAR bag at 1x, collect every ChannelState; report per-stage and
end-to-end latency percentiles, lost messages, CPU per frame of each node, and the arithmetic
floor of each stage beside the measurement (runtime/bench_floor.py). Up to 18 links run on the
crossroad (links in scenario order), 72 on somv2v/data/crossroad_72.yaml (nine link vehicles).
With ``repeats`` > 1 every figure is the median over the runs. Stages (ms, from the messages'
own stamps and timings):
  scar.wait      first scan published -> scar starts the frame (transport, pairing, queue)
  scar.features  feature extraction of one unordered link pair (wall time of the frame / pairs)
  scar.features_frame  feature extraction of the whole frame (all pairs, 2 threads)
  scar.infer     one batched ONNX Runtime inference for the whole frame
  scar.total     scar's work for the frame
  scar.publish   scar's frame done -> this ScattererMap published (the checks, and the maps published
                 before it)
  channel.wait   ScattererMap published -> channel model starts its batch (transport + queue)
  channel.model  the batched channel model of the link's batch (the worker's links whose maps arrived
                 together, somv2v/channel/batch.py): every link of the batch waits for all of it
  channel.publish  the batch done -> this ChannelState published (the states published before it)
  delivery       ChannelState published -> client received it
  end_to_end     first scan published -> client received the ChannelState
"""
from __future__ import annotations

import math
from pathlib import Path

STAGES = [("scar.wait", "scar.wait"), ("scar.features", "scar.features"),
          ("scar.feat_frame", "scar.features_frame"), ("scar.infer", "scar.infer_batch"),
          ("scar.total", "scar.total"), ("scar.publish", "scar.publish"), ("channel.wait", "channel.wait"),
          ("channel.model", "channel.model"), ("channel.publish", "channel.publish")]


def percentiles(values) -> dict:
    v = sorted(values)
    if not v:
        return {"p50": math.nan, "p90": math.nan, "p99": math.nan, "max": math.nan}

    def q(p):  # nearest-rank percentile
        return v[min(len(v) - 1, max(0, math.ceil(p / 100 * len(v)) - 1))]
    return {"p50": q(50), "p90": q(90), "p99": q(99), "max": v[-1]}


def backlog(stamps_ns, latencies_ms, settle_s: float = 0.5) -> dict:
    """Does the graph keep up with the stream? Per frame (stamp) its slowest state's latency, after the
    first ``settle_s`` (warm-up); the least-squares slope of that latency against the stamp (ms per s of
    stream) and the rise of its median from the first third of the frames to the last third (ms).

    Why a slope and not a bound: a graph whose work per frame is shorter than the frame period holds a
    flat latency however slow the machine, while one that is even 5 % too slow falls 5 ms further behind
    every 100 ms frame (50 ms per s), and that growth shows in the slope long before a fixed latency bound,
    which on its own also fails a fast graph on a slow machine."""
    import numpy as np
    worst: dict[int, float] = {}
    for s, lat in zip(stamps_ns, latencies_ms):
        worst[s] = max(lat, worst.get(s, -math.inf))
    t0 = min(worst) if worst else 0
    frames = sorted((s - t0, lat) for s, lat in worst.items() if s - t0 >= settle_s * 1e9)
    if len(frames) < 9:
        return {"frames": len(frames), "slope_ms_per_s": math.nan, "rise_ms": math.nan}
    t = np.array([f[0] for f in frames]) / 1e9
    lat = np.array([f[1] for f in frames])
    third = len(frames) // 3
    return {"frames": len(frames), "slope_ms_per_s": float(np.polyfit(t, lat, 1)[0]),
            "rise_ms": float(np.median(lat[-third:]) - np.median(lat[:third]))}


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
    runs = result.get("runs", 1)
    lost = f"{result['lost']} lost" + (f" (median of {runs} runs: {result['lost_each_run']})" if runs > 1 else "")
    extra = "".join(f", {k}:={v}" for k, v in (result.get("scar_params") or {}).items())
    where = (f" [{result['scenario']}, scar workers {result['scar_workers']}, channel workers "
             f"{result['channel_workers']}{extra}]" if "scenario" in result else "")
    floors = result.get("floors_ms") or {}
    lines = [f"{result['links']} link(s){where}: {result['received']}/{result['expected']} ChannelStates, {lost}",
             f"  {'stage':<15} {'p50':>8} {'p90':>8} {'p99':>8} {'max':>8}  (ms)" + ("   floor" if floors else "")]
    for stage, p in result["stages"].items():
        fl = floors.get(stage)
        lines.append(f"  {stage:<15} " + " ".join(f"{p[k]:>8.1f}" for k in ("p50", "p90", "p99", "max"))
                     + (f"  {fl:>6.2f}" if fl is not None else ""))
    cpu = result.get("cpu_ms_per_frame")
    from .bench_floor import usable_cores
    cores = usable_cores()   # a 100 ms frame gives 100 ms of CPU a core (it said 200 ms on 2 cores anywhere)
    if cpu:
        lines.append("  CPU per frame: " + ", ".join(f"{k} {v:.1f} ms" for k, v in sorted(cpu.items()))
                     + f" (total {sum(cpu.values()):.1f} ms of {100 * cores} ms on {cores} cores)")
    each = result.get("end_to_end_each_run")
    if each and len(each) > 1:
        lines.append("  end_to_end p99 of each run: " + ", ".join(f"{e['p99']:.1f}" for e in each) + " ms")
    return "\n".join(lines)


BENCH_BAG = "bags/bench_crossroad.mcap"   # the benchmarks' own bag: simulated (again) when too short


def ensure_bag(path, seconds, scenario=None, simulate_over=False) -> Path:
    """The bag at ``path`` if it holds ``seconds`` of scans; else one simulated there, but only where no file
    is (or where ``simulate_over``: the benchmarks' own default bag). A user's bag that is too short or
    unreadable is refused, never replaced (review, eighteenth session: `somv2v bench --bag MY.mcap` overwrote
    a short bag, and an unrecovered killed recording, with a simulated one)."""
    from somv2v.errors import SomError

    from .bag import bag_info, check_output_file
    from nodes.lidar_sim import simulate_to_bag
    p = check_output_file(path, "--bag")   # a directory or a device is never simulated over
    if p.is_file():
        try:
            have = bag_info(p)["duration_s"]
        except Exception as exc:   # BagError and whatever mcap raises on a damaged file
            if not simulate_over:
                raise SomError(f"{p}: cannot read it as a bag ({exc}); `somv2v bag recover` a killed recording, "
                               f"or give another --bag") from None
            have = None
        if have is not None and have >= seconds - 0.15:
            return p
        if not simulate_over:
            raise SomError(f"{p}: holds {have:.2f} s of scans, the run needs {seconds:g} s (left as it is; give "
                           f"a longer bag, fewer --seconds, or no --bag to simulate one)")
    p.parent.mkdir(parents=True, exist_ok=True)
    print(f"simulating {seconds:g} s of LiDAR scans into {p} ...", flush=True)
    simulate_to_bag(p, seconds=seconds, scenario=scenario)
    return p


SCENARIO_72 = "crossroad_72"


def plan(n_links: int, scar_workers=None, channel_workers=None):
    """(scenario, links, scar workers, channel workers) of one bench row."""
    from .client import all_link_names
    scenario = None if n_links <= 18 else SCENARIO_72
    names = all_link_names(scenario)
    if not 1 <= n_links <= len(names) or (scenario and n_links != len(names)):
        from somv2v.errors import SomError
        raise SomError(f"--links {n_links}: 1..18 (the crossroad) or 72 (crossroad_72)")
    pairs = len({tuple(sorted(l.split("-", 1))) for l in names[:n_links]})
    sw = scar_workers or (1 if n_links <= 18 else 2)
    cw = channel_workers or 2
    return scenario, names[:n_links], max(1, min(sw, pairs)), max(1, min(cw, n_links))


def _median_result(runs: list[dict]) -> dict:
    """Per stage and percentile, the median over the runs; counts and CPU likewise."""
    import statistics
    out = dict(runs[0])
    out["stages"] = {st: {k: statistics.median(r["stages"][st][k] for r in runs) for k in runs[0]["stages"][st]}
                     for st in runs[0]["stages"]}
    # the run of median losses, and its own count received: two medians of an even number of runs, each cut by
    # int(), left received + lost short of what was expected (10/10 and 7/10 gave "8/10, 1 lost": a review)
    mid = sorted(runs, key=lambda r: r["lost"])[(len(runs) - 1) // 2]
    out["lost"], out["received"] = mid["lost"], mid["received"]
    out["lost_each_run"] = [r["lost"] for r in runs]
    # each run's end-to-end percentiles: how far apart the runs behind the median are
    out["end_to_end_each_run"] = [r["stages"]["end_to_end"] for r in runs]
    out["cpu_ms_per_frame"] = {k: statistics.median(r["cpu_ms_per_frame"].get(k, 0.0) for r in runs)
                               for k in runs[0]["cpu_ms_per_frame"]}
    out["runs"] = len(runs)
    return out


def run_bench(link_counts=(1, 6, 18), seconds=5.0, bag=None, model=None, channel_procs=None, out=print,
              scar_workers=None, repeats=1, floors=True, scar_params=None):
    from .bag import bag_info
    from .graph import GraphRun
    from nodes.scar_model import load_model
    load_model(model)  # a missing or unfit model stops here with its name, before any process starts
    rows = [plan(n, scar_workers, channel_procs) for n in link_counts]
    bags = {}
    for scenario, *_ in rows:
        if scenario not in bags:
            default = BENCH_BAG if scenario is None else f"bags/bench_{scenario}.mcap"
            mine = bag if (bag and scenario is None) else None   # the user's bag is never simulated over
            bags[scenario] = ensure_bag(mine or default, seconds, scenario, simulate_over=mine is None)
    peak = None
    if floors:
        from .bench_floor import machine_peak
        peak = machine_peak()
        out(f"machine: {peak['gflops']:.0f} GFLOP/s (float32 GEMM, all cores), {peak['copy_gbs']:.1f} GB/s memcpy")
    results = []
    for (scenario, links, sw, cw) in rows:
        bagp = bags[scenario]
        frames = int(round(min(seconds, bag_info(bagp)["duration_s"] + 0.1) * 10))
        runs = []
        for _ in range(repeats):
            with GraphRun(links, model=model, channel_procs=cw, scar_workers=sw, scenario=scenario,
                          scar_params=scar_params) as g:
                g.wait_ready()
                cpu0 = g.cpu_seconds()
                # a longer bag (a --seconds of an earlier run) plays only the frames counted here
                rp = g.replay(bagp, duration=frames / 10)
                rec = g.collect(rp)
                cpu1 = g.cpu_seconds()
                rp.wait(5)
            res = summarize(rec, len(links), frames)
            # CPU per frame of each node: independent of how busy the machine is (2 cores = 200 ms per 100 ms frame)
            res["cpu_ms_per_frame"] = {k: (cpu1[k] - cpu0[k]) * 1e3 / frames for k in cpu1
                                       if k in cpu0 and not k.startswith("_")}
            runs.append(res)
        res = _median_result(runs)
        res.update(scar_workers=sw, channel_workers=cw, scenario=scenario or "crossroad", scar_params=scar_params or {})
        if floors:
            from .bench_floor import stage_floors
            res["floors_ms"] = stage_floors(bagp, links, scenario, model, peak, sw, cw)
        results.append(res)
        out(format_table(res))
    return results
