"""The master's cost of one heartbeat when clients publish and subscribe to thousands of topics.

    .venv/bin/python benchmarks/bench_master_heartbeat.py [--nodes 3] [--topics 4096] [--repeats 5]

A client review (31st session) found one heartbeat of 4,096 subscriptions cost the master 300-630 ms (1.1 s as
the third such node), so a few clients within the per-node limit stalled it and the launcher killed it as hung.
Prints the median cost of one heartbeat (ms) from the topic index (`Registry.publishers`) and from the walk it
replaced (every published topic against every subscription, tests/test_master_index.py's `walk`), in one run.
"""
import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from runtime import master  # noqa: E402
from tests.test_master_index import walk  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=3, help="clients, each publishing and subscribing --topics topics")
    ap.add_argument("--topics", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    reg = master.Registry()
    beats = []
    for n in range(a.nodes):
        topics = [f"/flood{n}/t{k}" for k in range(a.topics)]
        beats.append({"op": "heartbeat", "id": f"n{n}", "node": f"flood{n}", "pid": 1, "host": "elsewhere",
                      "endpoint": f"tcp://127.0.0.1:{6000 + n}", "pubs": {t: {"type": "LidarScan", "sent": 0} for t in topics},
                      # it subscribes to the others' topics (and to its own, which are published too)
                      "subs": {f"/flood{(n + 1) % a.nodes}/t{k}": {"type": "LidarScan"} for k in range(a.topics)}})
    for b in beats:
        reg.handle(b, 0.0)
    idx, old = [], []
    for _ in range(a.repeats):
        t = time.perf_counter()
        reg.handle(beats[-1], 0.0)
        idx.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        walk(reg, beats[-1]["subs"])
        old.append((time.perf_counter() - t) * 1e3)
    mi, mo = statistics.median(idx), statistics.median(old)
    print(f"{a.nodes} nodes x {a.topics} topics published, a heartbeat of {a.topics} subscriptions: "
          f"index {mi:.2f} ms, walk {mo:.1f} ms (median of {a.repeats}; ratio {mo / mi:.0f}x)")


if __name__ == "__main__":
    main()
