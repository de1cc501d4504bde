"""Subscribing from your own process: a small blocking client over the somv2v bus.

    from runtime.client import Subscriber, channel_topics
    with Subscriber(channel_topics(["Car1-Car2"])) as sub:
        for topic, state, recv_ns in sub:          # msgs.ChannelState
            print(state.link, state.summary["k_factor_db"])

The master (SOMV2V_MASTER_URI) tells it where the publishers are; they may start later.
No numpy/zmq knowledge needed beyond this; docs/streaming.md shows the raw pyzmq way.
"""
from __future__ import annotations

import collections
import numbers
import os
import threading
import time

import msgs

from .transport import RELIABLE_HWM, Node


def channel_topics(links):
    return [f"/links/{l}/channel" for l in links]


def all_link_names(scenario=None):
    from somv2v.world.scenario import load_scenario
    return [ln.name for ln in load_scenario(scenario).links]


SLICE_S = 0.02   # a waiting recv() holds the Subscriber's lock this long at a time
# messages a Subscriber holds, read from the bus and not yet returned by recv(): beyond that the oldest go, counted
# as `dropped` of their subscription (ROS 2's KEEP_LAST history). Before, it moved everything that had arrived
# into an unbounded queue: a reader sleeping 1 s a message read 139-s-old states, grew to 907 MB, and said
# `dropped 0` (a client probe, 23rd session)
MAX_QUEUED = RELIABLE_HWM


class SubscriberClosed(RuntimeError):
    """recv() on a Subscriber that is closed (also by another thread while recv() waited)."""


class Subscriber:
    """Topics of the bus, received in this process. Safe to share between threads: recv(), wait_connected()
    and close() take turns on one lock (a ZeroMQ socket is not thread-safe: two threads in recv() corrupted
    the heap and aborted the process; review, nineteenth session). Not across fork(): a child makes its own.

    Its heartbeats to the master go out from recv() and wait_connected(): a process that calls neither for
    over 3 s drops out of `somv2v topic list`, though its data keeps coming.

    It holds at most MAX_QUEUED messages not yet returned by recv(), the oldest dropped beyond that (counted in
    `dropped`), and a latest=True subscription only the newest message of each topic.

    By default it reads the bus in order and no more than it has room for, so a lossless publisher (`bag play
    -r 0`) is held back and loses nothing; a reader slower than a live stream then reads older and older
    messages (ZeroMQ holds ~1000 a publisher and drops the newest, seen later as seq gaps). ``depth=N`` keeps
    the newest N of each subscription instead, as ROS 2's KEEP_LAST history: every recv() drains what has
    arrived, and the older ones are dropped (counted) at once (a fault review, 30th session: a reader sleeping
    1 s a message read 39-s-old states with `dropped` 0)."""

    def __init__(self, topics, msg_type: str | None = None, latest: bool = False, name: str | None = None,
                 master_uri: str | None = None, prefix: bool = False, depth: int | None = None):
        """prefix=True: each entry of topics is a prefix ("/links/", "" = everything), as in ZeroMQ; with
        msg_type, messages of other types under the prefix are skipped (counted as other_type). depth: keep the
        newest N messages of each subscription (None: every message, in order, as the bus holds them)."""
        # a str is iterable: "/Car1/lidar" subscribed to eleven one-character topics (review, eighteenth session);
        # a generator was used up by the check and subscribed to nothing, which then counted as connected (a
        # client probe, 21st session): any iterable of names is taken as a list, and it must name one at least
        if isinstance(topics, (str, bytes)):
            raise TypeError(f"topics should be a list of topic names, got {topics!r}")
        try:
            topics = list(topics)
        except TypeError:
            raise TypeError(f"topics should be a list of topic names, got {topics!r}") from None
        if not all(isinstance(t, str) for t in topics):
            raise TypeError(f"topics should be a list of topic names, got {topics!r}")
        if not topics:
            raise ValueError("topics: give at least one topic name (or prefix=True with \"\" for every topic)")
        if depth is not None and (isinstance(depth, bool) or not isinstance(depth, numbers.Integral) or
                                  not 1 <= depth <= MAX_QUEUED):
            raise ValueError(f"depth {depth!r}: a whole number of messages from 1 to {MAX_QUEUED} (or None: all)")
        self.depth = None if depth is None else int(depth)
        if msg_type is not None and msg_type not in msgs.types.MESSAGE_TYPES:
            raise ValueError(f"msg_type {msg_type!r}: one of {', '.join(msgs.types.MESSAGE_TYPES)} (or None: any)")
        self._lock = threading.RLock()
        self._pid = os.getpid()
        self.node = Node(name or f"_client_{os.getpid()}", master_uri=master_uri)
        self._closed = False
        try:
            self.topics = [self.node.subscribe(t, msg_type, latest=latest, prefix=prefix) for t in topics]
        except BaseException:
            self.close()  # a refused topic (or no descriptor left) must not leak the node's sockets
            raise
        self._queue: collections.deque = collections.deque()   # ((topic, msg, recv_ns), subscription key)
        self._queued: collections.Counter = collections.Counter()   # subscription key -> messages in _queue
        self._read: collections.Counter = collections.Counter()     # subscription key -> returned by recv()
        self._turn = -1   # with a depth: the index in self.topics of the subscription read last (_pop_in_turn)

    def connected(self) -> bool:
        """True once every topic (prefix: at least one matching topic) has a known publisher endpoint."""
        return all(self.node.subs[t].endpoints for t in self.topics)

    def wait_connected(self, timeout_s: float = 10.0) -> bool:
        end = time.monotonic() + timeout_s
        while True:
            self._check_pid()
            with self._lock:
                self._fill(SLICE_S)
                if self.connected():
                    return True
            if time.monotonic() >= end:
                return False
            time.sleep(0)   # hand the GIL over: a thread waiting on the lock gets its turn

    def _check_pid(self) -> None:
        # its sockets belong to the parent's ZeroMQ context: polling them in a child hung for ever. Checked
        # before the lock: a parent thread that held it at fork() holds it in the child for ever (review)
        if os.getpid() != self._pid:
            raise RuntimeError("this Subscriber was made in the parent process (fork): make a new one in the child")

    def _fill(self, timeout_s):
        """Under the lock, after _check_pid."""
        if self._closed:
            raise SubscriberClosed("this Subscriber is closed")
        # no more than the queue has room for: the rest stays in ZeroMQ, whose high-water marks hold back a
        # lossless `bag play -r 0` (the node's whole drain, up to 10,000, was cut to MAX_QUEUED here and most of a
        # -r 0 replay dropped: review, 23rd session)
        room = MAX_QUEUED - len(self._queue) if self.depth is None else MAX_QUEUED   # depth: drain, keep the newest
        items = self.node.poll(timeout_s, max_items=max(1, room))
        if not items:
            return
        subs, q = self.node.subs, self._queue
        newer = set()   # latest-only topics that just got a newer message: an older one still queued goes
        for item in items:
            key = self.node._match(item[0])
            q.append((item, key))
            self._queued[key] += 1
            if subs[key].latest and not subs[key].several_publishers():
                newer.add(item[0])
        if newer:
            # the node keeps the newest of one drain; a reader still busy with the previous drain's got the
            # older one as well (a client probe, 23rd session)
            n_of = collections.Counter(e[0][0] for e in q if e[0][0] in newer)
            q = self._drop_oldest({t: n - 1 for t, n in n_of.items()}, lambda e: e[0][0])
        if self.depth is not None:   # each subscription's newest `depth`
            q = self._drop_oldest({k: n - self.depth for k, n in self._queued.items()}, lambda e: e[1])
        while len(q) > MAX_QUEUED:
            self._drop(q.popleft())

    def _drop_oldest(self, over: dict, group) -> collections.deque:
        """Drop, oldest first, ``over[g]`` queued messages of each group g (``group(entry)``: its topic or its
        subscription key; counted as dropped); the queue that is left."""
        if any(n > 0 for n in over.values()):
            kept = []
            for entry in self._queue:
                g = group(entry)
                if over.get(g, 0) > 0:
                    over[g] -= 1
                    self._drop(entry)
                    continue
                kept.append(entry)
            self._queue = collections.deque(kept)
        return self._queue

    def _pop_in_turn(self):
        """With a depth: the oldest queued message of the next subscription in turn that has one (round robin,
        as a ROS 2 executor serves its subscriptions). Oldest-first over the whole queue starved every topic but
        one: each drain re-queued the newest of each subscription in arrival order, so the topic published first
        in each frame was always at the head (a client review, 31st session: depth=1 over three links read one
        66 times and the other two never)."""
        keys = self.topics
        for j in range(1, len(keys) + 1):
            k = keys[(self._turn + j) % len(keys)]
            if self._queued[k] > 0:
                self._turn = (self._turn + j) % len(keys)
                for i, entry in enumerate(self._queue):
                    if entry[1] == k:
                        del self._queue[i]
                        return entry
        return self._queue.popleft()   # (a key outside self.topics: not expected)

    def _drop(self, entry) -> None:
        # a message that arrived and will not be delivered: a seq gap for the reader, so `dropped` (also in the
        # node's heartbeat, so `somv2v topic list` shows it); `received` already counted its arrival
        self._queued[entry[1]] -= 1
        self.node.subs[entry[1]].dropped += 1

    def recv(self, timeout_s: float | None = None):
        """(topic, msg, recv_time_ns), or None after timeout_s (None = wait forever). timeout_s 0 looks once
        without waiting (it still drains what has arrived and heartbeats, as pyzmq's poll(0) or rclpy's
        spin_once(timeout_sec=0)); a negative one is taken as 0."""
        if timeout_s is not None and (isinstance(timeout_s, bool) or not isinstance(timeout_s, numbers.Real)):
            # recv("1") was a bare comparison TypeError deep inside (a client probe, 21st session)
            raise TypeError(f"timeout_s should be seconds (a number) or None, got {timeout_s!r}")
        if timeout_s is not None and not timeout_s == timeout_s:
            raise ValueError("timeout_s is NaN: give seconds, or None to wait for ever")
        end = None if timeout_s is None else time.monotonic() + max(0.0, timeout_s)
        while True:
            self._check_pid()
            with self._lock:
                if self._closed:   # (also with messages still queued: use after close is an error)
                    raise SubscriberClosed("this Subscriber is closed")
                if not self._queue:
                    # at least one look, then wait in short slices: another thread may want the lock
                    self._fill(SLICE_S if end is None else max(0.0, min(end - time.monotonic(), SLICE_S)))
                elif self.depth is not None:
                    self._fill(0)      # what has arrived since, so that the newest `depth` are what is read
                elif time.monotonic() >= self.node._next_heartbeat:
                    # a heartbeat is due while messages are still held: send it. Before, heartbeats went out only
                    # on a refill, and a slow reader with a backlog vanished from `node list` / `topic info` (a
                    # client probe, 23rd session). Only the heartbeat: what has not been read yet stays in
                    # ZeroMQ's queues, whose high-water marks hold back a `bag play -r 0` (every message delivered)
                    self.node._heartbeat()
                if self._queue:
                    item, key = self._queue.popleft() if self.depth is None else self._pop_in_turn()
                    self._queued[key] -= 1
                    self._read[key] += 1
                    return item
            if end is not None and time.monotonic() >= end:
                return None
            time.sleep(0)   # hand the GIL over, so that a waiting recv(0) or close() takes the lock now

    def __iter__(self):
        """Messages as they come, until the Subscriber is closed (by another thread, say)."""
        while True:
            try:
                yield self.recv()
            except SubscriberClosed:
                return

    @property
    def stats(self) -> dict:
        """Per subscription: received (arrived, as `topic list`), dropped (seq gaps, and messages this Subscriber
        dropped past MAX_QUEUED or replaced by a newer latest one), malformed, other_type, read (returned by
        recv()) and queued (held, not read yet). For a topic of one publisher: read + queued + dropped + malformed
        = the messages published since the first one that arrived (other_type: those of other topics)."""
        # other_type too: docs/streaming.md promised it for a prefix with a type, and stats left it out (a
        # client probe, 23rd session); read and queued: received counted what had arrived, not what was read
        with self._lock:
            return {t: {"received": s.received, "dropped": s.dropped, "malformed": s.malformed,
                        "other_type": s.other_type, "read": self._read[t], "queued": self._queued[t]}
                    for t, s in self.node.subs.items()}

    def close(self):
        if os.getpid() != self._pid:
            self._closed = True   # an inherited one: the parent's sockets are the parent's to close
            return
        with self._lock:   # waits for a recv() in another thread to finish its slice (SLICE_S)
            if not self._closed:
                self._closed = True
                self.node.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
