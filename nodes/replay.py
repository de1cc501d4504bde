"""replay node: an MCAP bag -> its topics, with the original timing.

Parameters: bag (path, required), rate (1.0 = original speed; 0 = as fast as possible),
loop (false), start (seconds into the bag to begin at), topics (list; empty = all),
wait_subscribers (false; true = wait until every topic has a subscriber before starting),
wait_timeout (30 s).
Timing follows the messages' publish_time. Each message is published with a fresh
header.pub_time_ns and its original stamp; on loop k the stamps are shifted by k bag
lengths so that they keep increasing for the nodes downstream.
"""
from __future__ import annotations

import logging
import time

import msgs
from somv2v.errors import SomError

from runtime.bag import read_bag
from runtime.params import check_known, get
from runtime.transport import Node

log = logging.getLogger("replay")
KNOWN = {"bag", "rate", "loop", "start", "topics", "wait_subscribers", "wait_timeout"}


def load_schedule(path, topics=None, start_s: float = 0.0):
    """[(t_rel_s, topic, msg)] from start_s on, and the bag length in ns (for loop stamp shifts)."""
    rows, bad = [], 0
    for m in read_bag(path, topics or None):
        try:
            rows.append((m.publish_time_ns, m.topic, msgs.decode(m.payload)))
        except msgs.MessageError as exc:
            bad += 1
            if bad <= 3:
                log.warning("%s: skipping a malformed message in the bag: %s", m.topic, exc)
    if not rows:
        raise SomError(f"bag {path}: no somv2v messages" + (f" on {topics}" if topics else ""))
    t_first = rows[0][0]
    times = sorted({r[0] for r in rows})
    gaps = [b - a for a, b in zip(times, times[1:]) if b > a]
    period = sorted(gaps)[len(gaps) // 2] if gaps else 100_000_000
    length_ns = times[-1] - t_first + period
    t0 = t_first + int(start_s * 1e9)
    sched = [((t - t0) / 1e9, topic, msg) for t, topic, msg in rows if t >= t0]
    if not sched:
        raise SomError(f"bag {path}: start {start_s} s is past the end ({(times[-1] - t_first) / 1e9:.1f} s)")
    return sched, length_ns


def main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    bag = get(params, "bag", None, str, name)
    if not bag:
        raise SomError(f"{name}: parameter 'bag' (an MCAP file) is required, e.g. bag:=bags/crossroad.mcap")
    rate = get(params, "rate", 1.0, float, name)
    if rate < 0:
        raise SomError(f"{name}: rate {rate} must be >= 0")
    loop = get(params, "loop", False, bool, name)
    sched, length_ns = load_schedule(bag, get(params, "topics", [], list, name), get(params, "start", 0.0, float, name))
    node = Node(name, remaps)
    pubs = {}
    for _, topic, msg in sched:
        if topic not in pubs:
            pubs[topic] = node.advertise(topic, type(msg).__name__)
    try:
        if get(params, "wait_subscribers", False, bool, name):
            if not node.wait_for_subscribers(timeout_s=get(params, "wait_timeout", 30.0, float, name),
                                             should_stop=should_stop):
                log.warning("not every topic has a subscriber; starting anyway")
        log.info("replaying %d messages on %d topics from %s at rate %g%s", len(sched), len(pubs), bag, rate,
                 " (loop)" if loop else "")
        k = 0
        while not should_stop():
            wall0 = time.monotonic()
            for t_rel, topic, msg in sched:
                if rate > 0:
                    due = wall0 + t_rel / rate
                    while not should_stop():
                        left = due - time.monotonic()
                        if left <= 0:
                            break
                        node.spin_once(min(left, 0.1))
                if should_stop():
                    break
                if k:
                    msg.header.stamp_ns += length_ns  # cumulative: the same object is shifted once per loop
                pubs[topic].publish(msg)
            k += 1
            if not loop:
                break
        end = time.monotonic() + 0.3  # let the last messages leave and the counters reach the master
        while not should_stop() and time.monotonic() < end:
            node.spin_once(0.05)
    finally:
        node.close()
