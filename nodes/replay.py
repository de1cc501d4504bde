"""replay node: an MCAP bag -> its topics, with the original timing.

Parameters: bag (path, required), rate (1.0 = original speed; 0 = as fast as possible),
loop (false), start (seconds into the bag to begin at), duration (0 = to the end; else the
seconds of the bag to play from start, as ros2 bag play's --playback-duration: a message
published that long or more after the played span's first is not played), topics (list; empty = all),
wait_subscribers (false; true = wait until every topic has a subscriber before starting; a
mapping {topic: n} = wait until those topics have n subscribers, e.g. every scar worker),
wait_timeout (30 s).
Timing follows the messages' publish_time. The bag is streamed chunk by chunk
(runtime.bag.iter_bag): memory does not grow with its length. Each message is published
with a fresh header.pub_time_ns and its original stamp. With loop, the played span (from
`start` to the end) repeats with its period kept: the first message of a loop comes one
period after the last of the one before, and stamps are shifted by one played span per
loop, so that they keep increasing for the nodes downstream.
rate 0 waits for the subscribers (there is no timing to keep), keeps the node spinning
(heartbeats, subscription events) and blocks instead of dropping when a subscriber's queue
is full, so that every message is delivered.
"""
from __future__ import annotations

import logging
import time

import zmq

import msgs
from somv2v.errors import SomError

from runtime.bag import bag_topics, iter_bag
from runtime.params import check_known, get
from runtime.transport import Node

log = logging.getLogger("replay")
KNOWN = {"bag", "rate", "loop", "start", "duration", "topics", "wait_subscribers", "wait_timeout"}
DEFAULT_PERIOD_NS = 100_000_000


def messages(path, topics=None, start_s: float = 0.0):
    """(publish_time_ns, topic, msg) from start_s on, decoded one at a time; malformed ones are skipped."""
    bad = 0
    for m in iter_bag(path, topics or None, int(start_s * 1e9)):
        try:
            yield m.publish_time_ns, m.topic, msgs.decode(m.payload)
        except msgs.MessageError as exc:
            bad += 1
            if bad <= 3:
                log.warning("%s: skipping a malformed message in the bag: %s", m.topic, exc)


class Span:
    """What one pass over the bag covered: first/last publish time and stamp, and their periods (median gap of
    the first distinct values), so that the next loop starts one period after this one ends."""

    def __init__(self, keep: int = 2000):
        self.pub, self.stamp = [], []   # first `keep` distinct values
        self.keep = keep
        self.first_pub = self.last_pub = self.first_stamp = self.last_stamp = None
        self.count = 0

    def add(self, pub_ns: int, stamp_ns: int) -> None:
        self.count += 1
        if self.first_pub is None:
            self.first_pub, self.first_stamp = pub_ns, stamp_ns
        self.last_pub = max(pub_ns, self.last_pub if self.last_pub is not None else pub_ns)
        self.first_stamp = min(self.first_stamp, stamp_ns)
        self.last_stamp = max(stamp_ns, self.last_stamp if self.last_stamp is not None else stamp_ns)
        for vals, v in ((self.pub, pub_ns), (self.stamp, stamp_ns)):
            if len(vals) < self.keep and (not vals or vals[-1] != v):
                vals.append(v)

    @staticmethod
    def _period(vals) -> int:
        vals = sorted(set(vals))
        gaps = sorted(b - a for a, b in zip(vals, vals[1:]))
        return gaps[len(gaps) // 2] if gaps else DEFAULT_PERIOD_NS

    @property
    def pub_length_ns(self) -> int:
        return self.last_pub - self.first_pub + self._period(self.pub)

    @property
    def stamp_length_ns(self) -> int:
        return self.last_stamp - self.first_stamp + self._period(self.stamp)


def load_schedule(path, topics=None, start_s: float = 0.0):
    """[(t_rel_s, topic, msg)] from start_s on, and the played span in ns (small bags, tests)."""
    span, rows = Span(), []
    for pub, topic, msg in messages(path, topics, start_s):
        span.add(pub, msg.header.stamp_ns)
        rows.append((pub, topic, msg))
    if not rows:
        raise SomError(f"bag {path}: no somv2v messages" + (f" on {topics}" if topics else "")
                       + (f" from {start_s} s on (past the end?)" if start_s else ""))
    return [((t - span.first_pub) / 1e9, topic, msg) for t, topic, msg in rows], span.pub_length_ns


def _publish(node, pub, msg, lossless, should_stop) -> None:
    """Publish; with `lossless` (rate 0) a full subscriber queue makes us wait (spinning) instead of dropping."""
    while True:
        try:
            pub.publish(msg)
            return
        except zmq.Again:     # XPUB_NODROP + SNDTIMEO: the queue of a subscriber is full
            node.spin_once(0)
            if should_stop():
                return


def main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    bag = get(params, "bag", None, str, name)
    if not bag:
        raise SomError(f"{name}: parameter 'bag' (an MCAP file) is required, e.g. bag:=bags/crossroad.mcap")
    rate = get(params, "rate", 1.0, float, name)
    if rate < 0:
        raise SomError(f"{name}: rate {rate} must be >= 0")
    loop = get(params, "loop", False, bool, name)
    start = get(params, "start", 0.0, float, name)
    if start < 0:
        raise SomError(f"{name}: start {start} must be >= 0")
    duration = get(params, "duration", 0.0, float, name)
    if not duration >= 0:   # NaN too
        raise SomError(f"{name}: duration {duration} must be >= 0 (0: to the end of the bag)")
    topics = get(params, "topics", [], list, name)
    types = bag_topics(bag, topics or None)
    if not types:
        raise SomError(f"bag {bag}: no somv2v messages" + (f" on {topics}" if topics else ""))
    node = Node(name, remaps)
    pubs = {t: node.advertise(t, ty) for t, ty in types.items() if ty in msgs.types.MESSAGE_TYPES}
    if not pubs:
        raise SomError(f"bag {bag}: none of its topics has a somv2v message type ({types})")
    lossless = rate == 0
    if lossless:
        node._pub_sock.setsockopt(zmq.XPUB_NODROP, 1)  # block (below) instead of dropping at the high-water mark
        node._pub_sock.setsockopt(zmq.SNDTIMEO, 100)
    try:
        wait = get(params, "wait_subscribers", False, (bool, dict), name)
        if wait or lossless:
            if not node.wait_for_subscribers(timeout_s=get(params, "wait_timeout", 30.0, float, name),
                                             should_stop=should_stop, counts=wait if isinstance(wait, dict) else None):
                log.warning("not every topic has a subscriber; starting anyway")
        log.info("replaying %s (%d topics) at rate %g%s%s", bag, len(pubs), rate, f" from {start} s" if start else "",
                 " (loop)" if loop else "")
        k, span, wall0, stamp_shift, total = 0, None, time.monotonic(), 0, 0
        while not should_stop():
            this = Span()
            for pub_ns, topic, msg in messages(bag, topics, start):
                if should_stop():
                    break
                if duration and this.first_pub is not None and pub_ns - this.first_pub >= duration * 1e9:
                    break   # the played span ends here (a loop repeats this span)
                stamp = msg.header.stamp_ns
                this.add(pub_ns, stamp)
                t_rel = (pub_ns - this.first_pub) / 1e9
                if rate > 0:
                    due = wall0 + t_rel / rate
                    while not should_stop():
                        left = due - time.monotonic()
                        if left <= 0:
                            break
                        node.spin_once(min(left, 0.1))
                msg.header.stamp_ns = stamp + stamp_shift
                if topic in pubs:
                    _publish(node, pubs[topic], msg, lossless, should_stop)
                    total += 1
                node.spin_once(0)  # heartbeats and subscription events, also at rate 0
            if this.count == 0:
                if k == 0:
                    raise SomError(f"bag {bag}: nothing to play from {start} s on (past the end?)")
                break
            span = this
            k += 1
            if not loop or should_stop():
                break
            # the next loop starts one period after this one's last message, its stamps one span later
            wall0 += span.pub_length_ns / 1e9 / rate if rate > 0 else 0.0
            stamp_shift += span.stamp_length_ns
        log.info("published %d messages in %d loop(s)", total, k)
        end = time.monotonic() + 0.3  # let the last messages leave and the counters reach the master
        while not should_stop() and time.monotonic() < end:
            node.spin_once(0.05)
    finally:
        node.close()
