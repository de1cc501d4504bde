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
import os
import time

import msgs

from .transport import Node


def channel_topics(links):
    return [f"/links/{l}/channel" for l in links]


def all_link_names(scenario=None):
    from somv2v.world.scenario import load_scenario
    return [ln.name for ln in load_scenario(scenario).links]


class Subscriber:
    def __init__(self, topics, msg_type: str | None = None, latest: bool = False, name: str | None = None,
                 master_uri: str | None = None, prefix: bool = False):
        """prefix=True: each entry of topics is a prefix ("/links/", "" = everything), as in ZeroMQ."""
        # a str is iterable: "/Car1/lidar" subscribed to eleven one-character topics (review, eighteenth session)
        if isinstance(topics, (str, bytes)) or not all(isinstance(t, str) for t in topics):
            raise TypeError(f"topics should be a list of topic names, got {topics!r}")
        if msg_type is not None and msg_type not in msgs.types.MESSAGE_TYPES:
            raise ValueError(f"msg_type {msg_type!r}: one of {', '.join(msgs.types.MESSAGE_TYPES)} (or None: any)")
        self.node = Node(name or f"_client_{os.getpid()}", master_uri=master_uri)
        self._closed = False
        try:
            self.topics = [self.node.subscribe(t, msg_type, latest=latest, prefix=prefix) for t in topics]
        except BaseException:
            self.close()  # a refused topic (or no descriptor left) must not leak the node's sockets
            raise
        self._queue: collections.deque = collections.deque()

    def connected(self) -> bool:
        """True once every topic (prefix: at least one matching topic) has a known publisher endpoint."""
        return all(self.node.subs[t].endpoints for t in self.topics)

    def wait_connected(self, timeout_s: float = 10.0) -> bool:
        end = time.monotonic() + timeout_s
        while not self.connected() and time.monotonic() < end:
            self._fill(0.05)
        return self.connected()

    def _fill(self, timeout_s):
        if self._closed:
            raise RuntimeError("this Subscriber is closed")
        self._queue.extend(self.node.poll(timeout_s))

    def recv(self, timeout_s: float | None = None):
        """(topic, msg, recv_time_ns), or None after timeout_s (None = wait forever)."""
        if timeout_s is not None and not timeout_s == timeout_s:
            raise ValueError("timeout_s is NaN: give seconds, or None to wait for ever")
        end = None if timeout_s is None else time.monotonic() + timeout_s
        while not self._queue:
            left = 0.1 if end is None else end - time.monotonic()
            if left <= 0:
                return None
            self._fill(min(left, 0.1))
        return self._queue.popleft()

    def __iter__(self):
        while True:
            yield self.recv()

    @property
    def stats(self) -> dict:
        return {t: {"received": s.received, "dropped": s.dropped, "malformed": s.malformed}
                for t, s in self.node.subs.items()}

    def close(self):
        if not self._closed:
            self._closed = True
            self.node.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
