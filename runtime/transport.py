"""ZeroMQ pub/sub for somv2v nodes: one XPUB socket per publishing node, one SUB per subscribing node.

A message is two frames [topic, msgpack bytes] (msgs/README.md). Topics are found
through the master (runtime/master.py): each Node heartbeats what it publishes and
subscribes to, and connects its SUB socket to the endpoints the master returns.

Why these choices:
- XPUB instead of PUB: the publisher sees subscriptions, so a source node can wait until
  its topics have subscribers (ZeroMQ drops what is published before a SUB joins).
- "latest" (sensor) topics: CONFLATE does not work with multipart messages, so the node
  drains the socket itself, keeps the newest frame per topic and counts what it replaced.
- Everything runs in one thread with a poll loop: no locks, and a slow callback delays
  only its own node.
- Payloads of 64 KiB and more are sent with copy=False (pyzmq copies smaller ones anyway).
"""
from __future__ import annotations

import logging
import os
import socket
import time
import uuid
from dataclasses import dataclass, field
from typing import Callable

import msgpack
import zmq

import msgs
from . import config

log = logging.getLogger("transport")
ZERO_COPY_MIN = 64 * 1024
HEARTBEAT_S = 1.0
HEARTBEAT_FAST_S = 0.1  # while some subscribed topic has no known publisher yet
# ... or has gone quiet: its publisher may have died and respawned on another port, which the master's reply
# to the next heartbeat tells us (a respawned node is back on the bus within 0.1 s, not within a second)
QUIET_S = 0.3
MALFORMED_LOG_EVERY = 100


@dataclass
class PubStats:
    type: str
    sent: int = 0
    oversize: int = 0
    unheard: int = 0      # published while nobody subscribed: not encoded, not sent
    subscribers: int = 0


@dataclass
class SubStats:
    type: str
    latest: bool
    callback: Callable | None
    received: int = 0
    dropped: int = 0
    malformed: int = 0
    endpoints: set = field(default_factory=set)
    last_recv: float = 0.0   # monotonic time of the last message (0 = none yet)


class Publisher:
    def __init__(self, node: "Node", topic: str, msg_type: str):
        self.node, self.topic, self.msg_type = node, topic, msg_type
        self._topic_b = topic.encode()

    @property
    def subscribers(self) -> int:
        return self.node.pubs[self.topic].subscribers

    def publish(self, msg) -> bool:
        """Stamp header.pub_time_ns, encode and send. False (and counted) if over the size limit.
        With no subscriber the message is not even encoded (ZeroMQ would drop it anyway); counted as `unheard`."""
        msg.header.pub_time_ns = time.time_ns()
        if self.node.pubs[self.topic].subscribers <= 0:
            self.node.pubs[self.topic].unheard += 1
            return False
        return self.publish_raw(msgs.encode(msg))

    def publish_raw(self, payload: bytes) -> bool:
        stats = self.node.pubs[self.topic]
        if len(payload) > self.node.max_bytes:
            stats.oversize += 1
            log.warning("%s: message of %d bytes exceeds the limit of %d bytes (SOMV2V_MAX_MESSAGE_BYTES); not sent",
                        self.topic, len(payload), self.node.max_bytes)
            return False
        self.node._pub_sock.send_multipart([self._topic_b, payload], copy=len(payload) < ZERO_COPY_MIN)
        stats.sent += 1
        return True


class Node:
    """One participant on the bus. Create publishers and subscriptions, then spin()."""

    def __init__(self, name: str, remaps: dict | None = None, master_uri: str | None = None):
        self.name = name
        self.remaps = dict(remaps or {})
        self.id = f"{name}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.master_uri = master_uri or config.master_uri()
        self.max_bytes = config.max_message_bytes()
        self.ctx = zmq.Context()
        self.pubs: dict[str, PubStats] = {}
        self.subs: dict[str, SubStats] = {}
        self.endpoint: str | None = None
        self._pub_sock = None
        self._sub_sock = None
        self._master = self._master_socket()
        self._poller = zmq.Poller()
        self._poller.register(self._master, zmq.POLLIN)
        self._timers: list[list] = []  # [period_s, next_due, fn]
        self._next_heartbeat = 0.0
        self.master_seen = False
        self.stopped = False
        self.keep_raw = False  # poll() yields (msg, payload bytes) instead of msg: for the recorder
        # node-level counters the node program keeps (rejected, time_jumps, ...): sent with each heartbeat,
        # shown by `somv2v topic list`
        self.counters: dict[str, int] = {}

    # ------------------------------------------------------------ setup
    def resolve(self, topic: str) -> str:
        return self.remaps.get(topic, topic)

    def _master_socket(self):
        s = self.ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.SNDHWM, 4)  # heartbeats to a dead master must not pile up
        s.connect(self.master_uri)
        return s

    def advertise(self, topic: str, msg_type: str) -> Publisher:
        topic = self.resolve(topic)
        if msg_type not in msgs.types.MESSAGE_TYPES:
            raise config.ConfigError(f"cannot publish {topic}: unknown message type {msg_type!r}")
        if self._pub_sock is None:
            s = self.ctx.socket(zmq.XPUB)
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.XPUB_VERBOSER, 1)  # every (un)subscribe reaches us: count subscribers per topic
            s.setsockopt(zmq.SNDHWM, 1000)
            host = config.bind_host()
            s.bind(f"tcp://{host}:0")
            port = s.getsockopt_string(zmq.LAST_ENDPOINT).rsplit(":", 1)[1]
            self.endpoint = f"tcp://{config.advertise_host()}:{port}"
            self._pub_sock = s
            self._poller.register(s, zmq.POLLIN)
        self.pubs.setdefault(topic, PubStats(msg_type))
        self._next_heartbeat = 0.0
        return Publisher(self, topic, msg_type)

    def subscribe(self, topic: str, msg_type: str | None, callback: Callable | None = None, latest: bool = False) -> str:
        """callback(topic, msg, recv_time_ns). msg_type None = accept any message type.
        latest=True: sensor topic, only the newest message per spin is delivered, the rest counted as dropped."""
        topic = self.resolve(topic)
        if self._sub_sock is None:
            s = self.ctx.socket(zmq.SUB)
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.MAXMSGSIZE, self.max_bytes + 4096)
            s.setsockopt(zmq.RCVHWM, 1000)
            self._sub_sock = s
            self._poller.register(s, zmq.POLLIN)
        if topic not in self.subs:
            self._sub_sock.setsockopt(zmq.SUBSCRIBE, topic.encode())
        self.subs[topic] = SubStats(msg_type, latest, callback)
        self._next_heartbeat = 0.0
        return topic

    def count(self, key: str, n: int = 1) -> int:
        """Add n to the node counter `key` (shown by `somv2v topic list`); returns the new value."""
        self.counters[key] = self.counters.get(key, 0) + n
        return self.counters[key]

    def timer(self, period_s: float, fn: Callable) -> None:
        self._timers.append([period_s, time.monotonic() + period_s, fn])

    # ------------------------------------------------------------ master
    def _heartbeat(self) -> None:
        req = {"op": "heartbeat", "id": self.id, "node": self.name, "pid": os.getpid(), "host": socket.gethostname(),
               "endpoint": self.endpoint,
               "pubs": {t: {"type": p.type, "sent": p.sent, "oversize": p.oversize, "unheard": p.unheard,
                            "subscribers": p.subscribers}
                        for t, p in self.pubs.items()},
               "subs": {t: {"type": s.type, "received": s.received, "dropped": s.dropped, "malformed": s.malformed,
                            "latest": s.latest, "publishers": len(s.endpoints)} for t, s in self.subs.items()},
               "counters": dict(self.counters)}
        try:
            self._master.send_multipart([b"", msgpack.packb(req, use_bin_type=True)], zmq.NOBLOCK)
        except zmq.Again:
            pass
        now = time.monotonic()
        unresolved = any(not s.endpoints or (s.last_recv and now - s.last_recv > QUIET_S) for s in self.subs.values())
        self._next_heartbeat = time.monotonic() + (HEARTBEAT_FAST_S if unresolved or not self.master_seen
                                                   else HEARTBEAT_S)

    def _on_master_reply(self) -> None:
        while True:
            try:
                frames = self._master.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            try:
                rep = msgpack.unpackb(frames[-1], raw=False)
            except Exception:
                continue
            if not self.master_seen:
                log.debug("master found at %s", self.master_uri)
            self.master_seen = True
            for topic, pubs in (rep.get("publishers") or {}).items():
                st = self.subs.get(topic)
                if st is None:
                    continue
                want = {p["endpoint"] for p in pubs if p.get("endpoint")}
                for ep in want - st.endpoints:
                    if not self._endpoint_in_use(ep):
                        self._sub_sock.connect(ep)
                for ep in st.endpoints - want:
                    st.endpoints.discard(ep)
                    if not self._endpoint_in_use(ep):
                        try:
                            self._sub_sock.disconnect(ep)
                        except zmq.ZMQError:
                            pass
                st.endpoints = want

    def _endpoint_in_use(self, ep: str) -> bool:
        return any(ep in s.endpoints for s in self.subs.values())

    # ------------------------------------------------------------ loop
    def _on_subscription_events(self) -> None:
        while True:
            try:
                ev = self._pub_sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return
            if not ev:
                continue
            topic = ev[1:].decode(errors="replace")
            if topic in self.pubs:
                self.pubs[topic].subscribers += 1 if ev[0] == 1 else -1

    def _receive(self) -> list:
        """Drain the SUB socket. Returns [(topic, payload, recv_ns)] in arrival order, latest-topics collapsed."""
        out: list = []
        latest_at: dict[str, int] = {}
        for _ in range(10000):
            try:
                frames = self._sub_sock.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            now = time.time_ns()
            topic = frames[0].bytes.decode(errors="replace")
            st = self.subs.get(topic)
            if st is None:  # a prefix match of a longer topic name
                continue
            st.received += 1  # everything that arrived, malformed included
            st.last_recv = time.monotonic()
            if len(frames) != 2:
                st.malformed += 1
                self._log_malformed(topic, st, f"{len(frames)} frames, expected 2")
                continue
            item = (topic, frames[1].buffer, now)
            if st.latest:
                if topic in latest_at:
                    st.dropped += 1
                    out[latest_at[topic]] = None
                latest_at[topic] = len(out)
            out.append(item)
        return [i for i in out if i is not None]

    def _log_malformed(self, topic, st, why) -> None:
        if st.malformed <= 3 or st.malformed % MALFORMED_LOG_EVERY == 0:
            log.warning("%s: skipped malformed message #%d: %s", topic, st.malformed, why)

    def decode(self, topic: str, payload):
        """Decode a payload of a subscribed topic; None (counted, logged) if malformed."""
        st = self.subs[topic]
        try:
            return msgs.decode(payload, st.type)
        except msgs.MessageError as exc:
            st.malformed += 1
            self._log_malformed(topic, st, exc)
            return None

    def poll(self, timeout_s: float) -> list:
        """Wait up to timeout_s; return decoded [(topic, msg, recv_ns)]; also runs heartbeats and timers."""
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._heartbeat()
        deadline = min([now + timeout_s, self._next_heartbeat] + [t[1] for t in self._timers])
        wait_ms = max(0, int((deadline - now) * 1000))
        ready = dict(self._poller.poll(wait_ms))
        if self._master in ready:
            self._on_master_reply()
        if self._pub_sock is not None and self._pub_sock in ready:
            self._on_subscription_events()
        items = []
        if self._sub_sock is not None and self._sub_sock in ready:
            for topic, payload, recv_ns in self._receive():
                msg = self.decode(topic, payload)
                if msg is not None:
                    items.append((topic, (msg, bytes(payload)) if self.keep_raw else msg, recv_ns))
        now = time.monotonic()
        for t in self._timers:
            if now >= t[1]:
                t[1] = max(t[1] + t[0], now)  # no burst of catch-up calls after a stall
                t[2]()
        return items

    def spin_once(self, timeout_s: float = 0.1) -> None:
        for topic, msg, recv_ns in self.poll(timeout_s):
            cb = self.subs[topic].callback
            if cb is not None:
                cb(topic, msg, recv_ns)

    def spin(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        while not (self.stopped or should_stop()):
            self.spin_once(0.1)

    def wait_for_subscribers(self, topics=None, timeout_s: float = 30.0, should_stop=lambda: False) -> bool:
        """Block (spinning) until every published topic has a subscriber; False on timeout."""
        topics = [self.resolve(t) for t in topics] if topics else list(self.pubs)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not should_stop():
            if all(self.pubs[t].subscribers > 0 for t in topics):
                return True
            self.spin_once(0.02)
        return all(self.pubs[t].subscribers > 0 for t in topics)

    def close(self) -> None:
        if self.stopped and self.ctx.closed:
            return
        self.stopped = True
        if self._pub_sock is not None:
            self._pub_sock.close(linger=200)  # let what was just published leave (bounded)
        try:
            self._master.send_multipart([b"", msgpack.packb({"op": "bye", "id": self.id})], zmq.NOBLOCK)
            self._master.close(linger=100)  # let the bye leave; bounded if the master is gone
        except zmq.ZMQError:
            pass
        self.ctx.destroy(linger=0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
