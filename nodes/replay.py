"""replay node: an MCAP bag -> its topics, with the original timing.

Parameters: bag (path, required), rate (1.0 = original speed; 0 = as fast as possible),
loop (false), start (seconds into the bag to begin at), duration (0 = to the end; else the
seconds of the bag to play from start, as ros2 bag play's --playback-duration: a message
published that long or more after the played span's first is not played), topics (list; empty = all),
wait_subscribers (false; true = wait until every topic has a subscriber before starting; a
mapping {topic: n} = wait until those topics have n subscribers, e.g. every scar worker),
wait_timeout (30 s), lead_ms (0 = auto: twice the slowest of the last reads + 10 ms; at most 500 ms).
Timing follows the messages' publish_time. The bag is streamed chunk by chunk
(runtime.bag.iter_bag): memory does not grow with its length. The messages due together (a frame's
scans) are read and decoded ``lead_ms`` before they are due and then published back to back: the
reading falls before the frame, not between its scans or during the pipeline's work on the frame
before (play_pass). Each message is published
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
from collections import deque

import zmq

import msgs
from somv2v.errors import SomError

from runtime.bag import bag_topics, iter_bag
from runtime.pacing import lead_param, lead_s, spin_until
from runtime.params import check_known, get, params_checked
from runtime.transport import Node, full_name

log = logging.getLogger("replay")
KNOWN = {"bag", "rate", "loop", "start", "duration", "topics", "wait_subscribers", "wait_timeout", "lead_ms"}
DEFAULT_PERIOD_NS = 100_000_000


def messages(path, topics=None, start_s: float = 0.0, skipped: dict | None = None):
    """(publish_time_ns, topic, msg) from start_s on, decoded one at a time; malformed ones are skipped and
    counted in ``skipped["malformed"]``, kept across loops: the count was local to a pass, so a looped bag
    warned three times a pass without end, and the total was said nowhere (a bag review)."""
    skipped = {} if skipped is None else skipped
    for m in iter_bag(path, topics or None, int(start_s * 1e9)):
        try:
            yield m.publish_time_ns, m.topic, msgs.decode(m.payload)
        except msgs.MessageError as exc:
            n = skipped["malformed"] = skipped.get("malformed", 0) + 1
            if n <= 3:
                log.warning("%s: skipping a malformed message in the bag: %s%s", m.topic, exc,
                            " (further ones are counted, not logged)" if n == 3 else "")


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


READS_KEPT = 10       # reads the automatic lead looks back on
TOGETHER_NS = 1_000_000   # messages published within 1 ms of each other in the bag are read as one batch
MAX_LEAD_S = 0.5      # the lead never reaches further ahead than this


def read_lead(recent_s, lead_ms: float = 0.0) -> float:
    """Seconds before a batch's due time at which reading it starts (runtime.pacing.lead_s): at most
    MAX_LEAD_S, and that (at once) with no read yet to go by, as a pass's first batch is read before
    anything runs."""
    return lead_s(recent_s, MAX_LEAD_S, lead_ms)


class ReadAhead:
    """Pure: (publish_time_ns, topic, msg) from an iterator in batches. A batch is the head (read with the
    batch before) and every message published within ``window_ns`` of it; the message after the batch is
    read with it and becomes the next head. So reading a batch (decompressing its chunk, decoding) is
    done before its first message is due, and no read falls between its publications: a frame's scans
    leave back to back, and the reading falls before the frame, not during the pipeline's work on it."""

    def __init__(self, src):
        self.src = iter(src)
        self.head = next(self.src, None)

    def batch(self, window_ns: int) -> list:
        if self.head is None:
            return []
        out, self.head = [self.head], None
        for item in self.src:
            if item[0] - out[0][0] <= window_ns:
                out.append(item)
            else:
                self.head = item
                break
        return out


GAP_NS = 2_000_000_000   # a bag with no message this long (bag time) says so as it plays it


def play_pass(src, publish, wait_until, clock, wall0: float, rate: float, duration_s: float = 0.0,
              lead_ms: float = 0.0, should_stop=lambda: False, reads=None, opens=None, say=None) -> "Span":
    """One pass over the bag (pure: transport, clock and waiting come in): publish(topic, msg) each message
    at wall0 + its time into the pass / rate (rate 0: at once), with its original stamp. Each batch
    (ReadAhead: the messages published within TOGETHER_NS of its head, as a frame's scans) is read
    ``read_lead`` before its head is due; so is the pass's first message (a loop's next pass is opened
    before it is due, not right after the last pass). The batch window is fixed, not the lead: a lead
    grown by one slow read must not make the next batch, its read and the lead after it grow in turn.
    ``duration_s``: a message that far or further after the pass's first is not played.
    Returns the pass's Span; ``reads`` (a deque) keeps the recent read times across passes, ``opens`` the
    recent passes' opening times: a pass is opened that far ahead, not by the batches' reads (an opening
    with --start seeks and reads the bag's first half second, 10-50 ms, while a batch takes 1-3 ms, so
    each --loop --start pass's first frame left 8-57 ms late; a probe, 21st session)."""
    reads = reads if reads is not None else deque(maxlen=READS_KEPT)
    opens = opens if opens is not None else deque(maxlen=READS_KEPT)
    if rate > 0:
        wait_until(wall0 - read_lead(opens, lead_ms))
    t0 = clock()
    this, ahead = Span(), ReadAhead(src)
    first = ahead.head[0] if ahead.head is not None else None
    opened = clock() - t0   # opening the bag and reading its first message: part of the first batch's read
    opens.append(opened)
    prev = first
    while ahead.head is not None and not should_stop():
        if say is not None and ahead.head[0] - prev > GAP_NS:
            # a hole in the recording is played as one (the graph rides through it), but in silence it looked
            # like a stalled replay (a restart probe, 23rd session)
            say(f"the bag has no message for {(ahead.head[0] - prev) / 1e9:.1f} s from {(prev - first) / 1e9:.1f} s "
                f"into this pass (a gap in the recording){'; waiting' if rate > 0 else ''}")
        prev = ahead.head[0]
        if rate > 0:
            wait_until(wall0 + (ahead.head[0] - first) / 1e9 / rate - read_lead(reads, lead_ms))
        t0 = clock()
        batch = ahead.batch(TOGETHER_NS)
        reads.append(clock() - t0 + opened)
        opened = 0.0
        for pub_ns, topic, msg in batch:
            if should_stop() or (duration_s and pub_ns - first >= duration_s * 1e9):
                return this   # the played span ends here (a loop repeats this span)
            this.add(pub_ns, msg.header.stamp_ns)
            if rate > 0:
                wait_until(wall0 + (pub_ns - first) / 1e9 / rate)
            publish(topic, msg)
    return this


def main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    bag = get(params, "bag", None, str, name)
    if not bag:
        raise SomError(f"{name}: parameter 'bag' (an MCAP file) is required, e.g. bag:=bags/crossroad.mcap")
    rate = get(params, "rate", 1.0, float, name)
    if not 0 <= rate < float("inf"):   # inf published everything at once, before anyone subscribed
        raise SomError(f"{name}: rate {rate} must be >= 0 and finite (0: as fast as possible)")
    loop = get(params, "loop", False, bool, name)
    start = get(params, "start", 0.0, float, name)
    if not 0 <= start < 9.2e9:      # inf: an OverflowError in the stamp arithmetic
        raise SomError(f"{name}: start {start} must be >= 0 and finite")
    duration = get(params, "duration", 0.0, float, name)
    if not duration >= 0:   # NaN too
        raise SomError(f"{name}: duration {duration} must be >= 0 (0: to the end of the bag)")
    lead_ms = lead_param(params, name)
    topics = get(params, "topics", [], list, name)
    # a relative name is in the root namespace, as the recorder and the client take it (a bag probe, 21st session)
    topics = [full_name(t) for t in topics]
    types = bag_topics(bag, topics or None)
    if not types:
        raise SomError(f"bag {bag}: no somv2v messages" + (f" on {topics}" if topics else ""))
    if not any(ty in msgs.types.MESSAGE_TYPES for ty in types.values()):
        raise SomError(f"bag {bag}: none of its topics has a somv2v message type ({types})")
    wait = get(params, "wait_subscribers", False, (bool, dict), name)
    wait_timeout = get(params, "wait_timeout", 30.0, float, name)
    params_checked()
    node = Node(name, remaps)
    pubs = {t: node.advertise(t, ty) for t, ty in types.items() if ty in msgs.types.MESSAGE_TYPES}
    lossless = rate == 0
    if lossless:
        node._pub_sock.setsockopt(zmq.XPUB_NODROP, 1)  # block (below) instead of dropping at the high-water mark
        node._pub_sock.setsockopt(zmq.SNDTIMEO, 100)
    try:
        if wait or lossless:
            if not node.wait_for_subscribers(timeout_s=wait_timeout,
                                             should_stop=should_stop, counts=wait if isinstance(wait, dict) else None):
                log.warning("not every topic has a subscriber; starting anyway")
        log.info("replaying %s (%d topics) at rate %g%s%s", bag, len(pubs), rate, f" from {start} s" if start else "",
                 " (loop)" if loop else "")
        k, span, wall0, stamp_shift, total = 0, None, time.monotonic(), 0, 0
        reads, opens = deque(maxlen=READS_KEPT), deque(maxlen=READS_KEPT)

        def wait_until(t):
            spin_until(node, t, should_stop)

        def publish(topic, msg):
            nonlocal total
            msg.header.stamp_ns += stamp_shift
            if topic in pubs:
                _publish(node, pubs[topic], msg, lossless, should_stop)
                total += 1
            node.spin_once(0)  # heartbeats and subscription events, also at rate 0

        skipped = node.counters   # "malformed": shown by `somv2v topic list` with the node's heartbeat
        while not should_stop():
            this = play_pass(messages(bag, topics, start, skipped), publish, wait_until, time.monotonic, wall0, rate,
                             duration, lead_ms, should_stop, reads, opens, say=log.info)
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
        bad = skipped.get("malformed", 0)
        log.info("published %d messages in %d loop(s)%s", total, k,
                 f"; skipped {bad} malformed message(s) of the bag" + (" (counted over every loop)" if k > 1 else "")
                 if bad else "")
        end = time.monotonic() + 0.3  # let the last messages leave and the counters reach the master
        while not should_stop() and time.monotonic() < end:
            node.spin_once(0.05)
    finally:
        node.close()
