"""Benchmark: does the live Foxglove view cost the 18-link pipeline its latency?

    .venv/bin/python benchmarks/bench_view.py [--seconds 10] [--links 18]

Replays a simulated bag at 1x through scar + 2 channel processes (runtime.graph, as the replay
test), twice: without the view, then with the `foxglove` node and a Foxglove WebSocket client in
its own process, subscribed to what the committed layout (docs/foxglove/somv2v_layout.json) shows:
the six clouds, /tf, the vehicles, the visible link scenes and the plotted summaries
(--all-topics: every channel). Prints, for both runs: ChannelStates delivered, end-to-end latency
p50 / p99 / max, each node's CPU time per frame (from /proc: what the view adds, whatever the load),
and what the client received per second.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def layout_topics():
    cfg = json.loads((Path(__file__).resolve().parents[1] / "docs/foxglove/somv2v_layout.json").read_text())["configById"]
    out = {"/tf"}
    for k, v in cfg.items():
        if k.startswith("3D!"):
            out |= {t for t, c in v["topics"].items() if c.get("visible")}
        elif k.startswith("Plot!"):
            out |= {p["value"].rsplit(".", 1)[0] for p in v["paths"]}
        elif k.startswith("RawMessages!"):
            out.add(v["topicPath"])
    return out


def client(port, stop, out, topics):
    """A Foxglove WebSocket client (own process): subscribes to `topics` (None = all), counts what arrives."""
    from websockets.sync.client import connect
    stats = {"messages": 0, "bytes": 0, "t0": None, "t1": None}
    end = time.monotonic() + 60
    while True:
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
                         open_timeout=2, max_size=None)
            break
        except OSError:
            if time.monotonic() > end or stop.is_set():
                return
            time.sleep(0.3)
    with ws:
        subs = 0
        while not stop.is_set():
            try:
                raw = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(raw, str):
                op = json.loads(raw)
                if op["op"] == "advertise":
                    chans = [c for c in op["channels"] if topics is None or c["topic"] in topics]
                    new = [{"id": subs + i + 1, "channelId": c["id"]} for i, c in enumerate(chans)]
                    subs += len(new)
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            stats["messages"] += 1
            stats["bytes"] += len(raw)
            if stats["t0"] is None:
                stats["t0"] = time.monotonic()
            stats["t1"] = time.monotonic()
    out.put(stats)


def run(bag, links, view: bool, topics=None):
    import multiprocessing as mp
    from runtime.bench import percentiles
    from runtime.graph import GraphRun, free_port
    port = free_port()
    extra = [{"node": "foxglove", "params": {"port": port, "links": links, "max_points": 30000}}] if view else []
    ctx = mp.get_context("spawn")
    stop, q = ctx.Event(), ctx.Queue()
    stats, th = {}, None
    with GraphRun(links, channel_procs=2, extra_nodes=extra) as g:
        g.wait_ready()
        if view:
            th = ctx.Process(target=client, args=(port, stop, q, topics), daemon=True)
            th.start()
            time.sleep(3.0)    # the client connects and subscribes before the replay starts
        cpu0 = g.cpu_seconds()
        rp = g.replay(bag, rate=1.0)
        got = g.collect(rp)
        rp.wait(10)
        cpu1 = g.cpu_seconds()
        stop.set()
        if th:
            stats = q.get(timeout=10)
            th.join(5)
    lat = percentiles([r.latency_ms for r in got])
    frames = max(1, len({r.stamp_ns for r in got}))
    # nodes in both readings only (one missing from the first would count its whole life)
    cpu = {n: (cpu1[n] - cpu0[n]) / frames * 1e3 for n in cpu1 if n in cpu0 and n != "master"}
    line = (f"{'with view' if view else 'no view  '}: {len(got)} ChannelStates, end-to-end p50 {lat['p50']:.1f} "
            f"p99 {lat['p99']:.1f} max {lat['max']:.1f} ms")
    if view and stats.get("t0"):
        dt = max(stats["t1"] - stats["t0"], 1e-9)
        line += f"; the client got {stats['messages'] / dt:.0f} messages/s, {stats['bytes'] / dt / 1e6:.1f} MB/s"
    print(line, flush=True)
    print("    CPU per frame (ms): " + ", ".join(f"{n} {v:.1f}" for n, v in sorted(cpu.items())), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--links", type=int, default=18)
    ap.add_argument("--all-topics", action="store_true", help="the client subscribes to every channel")
    a = ap.parse_args()
    from nodes.lidar_sim import simulate_to_bag
    from runtime.client import all_link_names
    links = all_link_names()[: a.links]
    with tempfile.TemporaryDirectory() as d:
        bag = Path(d) / "scans.mcap"
        simulate_to_bag(bag, seconds=a.seconds)
        print(f"{len(links)} links, {a.seconds:g} s at 1x; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        run(bag, links, view=False)
        run(bag, links, view=True, topics=None if a.all_topics else layout_topics())


if __name__ == "__main__":
    main()
