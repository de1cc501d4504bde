"""Synthetic LiDAR source: exercises the runtime without the world model (tests, benchmark of the bus).

Parameters: vehicles (list), rate_hz (0 = as fast as possible), n_points, frames (0 = forever),
wait_subscribers (bool), crash_after (frames; exits with code 1, for respawn tests).
"""
from __future__ import annotations

import os
import time

from msgs import examples

from runtime.params import check_known, get
from runtime.transport import Node

KNOWN = {"vehicles", "rate_hz", "n_points", "frames", "wait_subscribers", "crash_after"}


def lidar_main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    vehicles = get(params, "vehicles", ["Car1", "Car2"], list, name)
    rate = get(params, "rate_hz", 10.0, float, name, lo=0, hi=100_000)   # 0: as fast as possible
    n_points = get(params, "n_points", 1000, int, name, lo=0)   # -5 was a numpy traceback at the first publish
    frames = get(params, "frames", 0, int, name, lo=0)        # 0 = forever; -1 published nothing, rc 0
    crash_after = get(params, "crash_after", 0, int, name)
    wait = get(params, "wait_subscribers", False, bool, name)   # before the Node: launch --check stops there
    node = Node(name, remaps)
    pubs = {v: node.advertise(f"/{v}/lidar", "LidarScan") for v in vehicles}
    try:
        if wait:
            node.wait_for_subscribers(timeout_s=30, should_stop=should_stop)
        t0 = time.monotonic()
        seq = 0
        while not should_stop() and (frames == 0 or seq < frames):
            if crash_after and seq >= crash_after:
                os._exit(1)
            for v, p in pubs.items():
                p.publish(examples.lidar_scan(v, seq=seq, n_points=n_points))
            seq += 1
            node.spin_once(0)  # heartbeats and subscription events even at rate 0, where there is no wait below
            due = t0 + seq / rate if rate > 0 else time.monotonic()
            while not should_stop():
                left = due - time.monotonic()
                if left <= 0:
                    break
                node.spin_once(left)
        # stay up briefly so the last frame drains and the heartbeat shows the counters
        end = time.monotonic() + 0.3
        while not should_stop() and time.monotonic() < end:
            node.spin_once(0.05)
    finally:
        node.close()
