"""Benchmark: a node under a flood of distinct XPUB subscriptions from one raw peer (a fault probe, 22nd session).

    PYTHONPATH=. .venv/bin/python benchmarks/bench_sub_flood.py [--subscriptions 100000] [--topics 60] [--seconds 15]

A node advertises N topics; a raw XSUB connected to its port sends M distinct subscriptions that cover none of
them (b"\\x01/zz/<random>"), 5000 at a time between the node's polls. Prints how many the node kept and ignored,
the longest single `spin_once` (the node's loop: heartbeats, its own work), and the growth of the process's peak
memory. Before the fix (the code of 8a76105), 5000 subscriptions took one poll 54 s.
"""
from __future__ import annotations

import argparse
import os
import resource
import threading
import time

import zmq


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--subscriptions", type=int, default=100_000)
    ap.add_argument("--topics", type=int, default=60)
    ap.add_argument("--seconds", type=float, default=15.0)
    a = ap.parse_args(argv)
    from runtime import master, transport
    from runtime.graph import free_port
    uri = f"tcp://127.0.0.1:{free_port()}"
    os.environ["SOMV2V_MASTER_URI"] = uri
    stop = threading.Event()
    th = threading.Thread(target=master.serve, kwargs={"uri": uri, "should_stop": stop.is_set}, daemon=True)
    th.start()
    time.sleep(0.5)
    node = transport.Node("victim")
    for i in range(a.topics):
        node.advertise(f"/links/L{i}/channel", "ChannelState")
    ctx = zmq.Context()
    raw = ctx.socket(zmq.XSUB)
    raw.setsockopt(zmq.SNDHWM, 0)
    raw.connect(node.endpoint)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    worst, sent, end = 0.0, 0, time.monotonic() + a.seconds
    while time.monotonic() < end:
        if sent < a.subscriptions:
            for _ in range(min(5000, a.subscriptions - sent)):
                raw.send(b"\x01/zz/" + os.urandom(8).hex().encode())
                sent += 1
        t0 = time.perf_counter()
        node.spin_once(0.0)
        worst = max(worst, time.perf_counter() - t0)
    grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    print(f"sent {sent} subscriptions to a node of {a.topics} topics: kept {len(node._subscriptions)}, ignored "
          f"{node.counters.get('subscriptions_ignored', 0)}; longest poll {worst * 1e3:.1f} ms; peak memory +{grown:.0f} MB")
    raw.close()
    ctx.destroy(0)
    node.close()
    stop.set()


if __name__ == "__main__":
    main()
