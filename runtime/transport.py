"""ZeroMQ pub/sub for somv2v nodes: one XPUB socket per publishing node, one SUB per subscribing node.

A message is two frames [topic, msgpack bytes] (msgs/README.md). Topics are found
through the master (runtime/master.py): each Node heartbeats what it publishes and
subscribes to, and connects its SUB socket to the endpoints the master returns.

Why these choices:
- XPUB instead of PUB: the publisher sees subscriptions, so a source node can wait until
  its topics have subscribers (ZeroMQ drops what is published before a SUB joins).
- "latest" (sensor) topics: CONFLATE does not work with multipart messages, so the node
  drains the socket itself and keeps the newest frame per topic. They have their own SUB
  socket with a small high-water mark (LATEST_HWM), and sensor publishers use a small one
  too, so a slow reader queues a few scans, not a thousand.
- Drops are counted from `seq` gaps at the subscriber, per topic: whatever lost a message
  (a high-water mark on either side, a replaced latest frame) shows up as `dropped`.
- A subscriber never disconnects an endpoint: libzmq aborts (`!_more`, fq.cpp) when a pipe
  is terminated while a multipart message from it is half read. A publisher the master has
  not listed for GONE_S (out of its grace period) is left by replacing the whole SUB socket
  (connected again to the publishers still listed): its port, given by the OS to the next
  process that asks, must not feed this graph another's data (a restart probe, 23rd session:
  a scar node read a second graph's scans for minutes through a dead publisher's port).
- Subscriptions use ZeroMQ prefix semantics end to end: `subscribe("/links/", prefix=True)`
  or a raw SUB with any prefix makes every matching publisher send.
- Everything runs in one thread with a poll loop: no locks, and a slow callback delays
  only its own node.
- Payloads of 64 KiB and more are sent with copy=False (pyzmq copies smaller ones anyway).
"""
from __future__ import annotations

import collections
import dataclasses
import errno
import logging
import os
import socket
import threading
import time
import uuid
import weakref
from dataclasses import dataclass, field
from typing import Callable

import msgpack
import zmq

import msgs
from . import config, curve
from .log_limit import ReasonLog

log = logging.getLogger("transport")
ZERO_COPY_MIN = 64 * 1024
SIZE_SLACK = 4096   # a subscriber's sockets take payloads up to the message limit + this (the topic frame, headroom)
HEARTBEAT_S = 1.0
HEARTBEAT_FAST_S = 0.1  # while some subscribed topic has no known publisher yet
# ... or has gone quiet: its publisher may have died and respawned on another port, which the master's reply
# to the next heartbeat tells us (a respawned node is back on the bus within 0.1 s, not within a second)
QUIET_S = 0.3
MALFORMED_LOG_EVERY = 100
MASTER_LOST_S = 5.0      # a master that answered and has been silent this long is said to be gone (once)
SUB_EVENTS_PER_POLL = 500    # XPUB subscription events handled a poll (a flood waits for the node's own work)
MAX_PREFIXES = 10_000        # distinct subscription prefixes kept; a graph of 72 links has a few hundred
RELIABLE_HWM = 1000     # messages queued per connection and side for derived topics
LATEST_HWM = 100          # for sensor (latest-only) topics: 1.7 s of six vehicles at 10 Hz (~30 MB of scans)
SENSOR_TYPES = {"LidarScan"}  # published with the small high-water mark
RECONNECT_IVL_MAX_MS = 5000   # a vanished publisher's endpoint is retried at most this often
# a connected publisher the settled master has not listed this long is left (see the module doc); as long as a DDS
# participant's lease (Fast DDS 20 s): a node busy or stopped for seconds is not cut off for it
GONE_S = 20.0
MAX_SEQ_GAP = 1_000_000       # a larger jump is a restarted (or lying) publisher, not a million lost messages


@dataclass
class PubStats:
    type: str
    sent: int = 0
    oversize: int = 0
    unheard: int = 0      # published while nobody subscribed: not encoded, not sent
    subscribers: int = 0  # subscriptions (exact or prefix) that match this topic
    largest: int = 0      # bytes of the largest payload sent: a subscriber with a lower limit can say so


@dataclass
class SubStats:
    type: str
    latest: bool
    callback: Callable | None
    prefix: bool = False  # ZeroMQ prefix semantics: every topic that starts with the key
    received: int = 0
    dropped: int = 0      # seq gaps between consecutive delivered messages of a topic
    malformed: int = 0
    other_type: int = 0   # a prefix subscription with a type: messages of another type under the prefix, skipped
    too_large: int = 0    # publishers whose messages exceed this process's limit (ZeroMQ drops each connection)
    endpoints: set = field(default_factory=set)           # publishers the master lists for it
    last_seq: dict = field(default_factory=dict)           # topic -> seq of the last delivered message
    replaced: dict = field(default_factory=dict)           # topic -> latest frames replaced in this drain
    skipped: dict = field(default_factory=dict)            # topic -> malformed messages since its last good one
    reasons: ReasonLog = field(default_factory=lambda: ReasonLog(3, MALFORMED_LOG_EVERY))
    last_recv: float = 0.0   # monotonic time of the last message (0 = none yet)
    several_since: float | None = None   # monotonic time since when an exact topic has had several publishers
    several_warned: bool = False

    def several_publishers(self) -> bool:
        """An exact topic with more than one publisher (a duplicate driver, a bag played beside the live sensor):
        its messages interleave two streams, so one arrival must not replace another's, nor seq gaps count."""
        return not self.prefix and len(self.endpoints) > 1


# fields of the stats that are bookkeeping, not counters for the heartbeat
_NOT_SENT = {"callback", "endpoints", "last_seq", "replaced", "skipped", "reasons", "last_recv", "several_since",
             "several_warned"}
DESCRIPTOR_RESERVE = 16   # file descriptors left free for the program itself when connecting (see _descriptor_left)
SEVERAL_PUBLISHERS_WARN_S = 5.0   # a respawned publisher overlaps its dead self in the master's list for a while


def _counters(stats) -> dict:
    """Every counter of a PubStats/SubStats, by field name: a new field reaches `topic list` without edits here."""
    return {f.name: getattr(stats, f.name) for f in dataclasses.fields(stats) if f.name not in _NOT_SENT}


def full_name(topic):
    """A topic's full name: a relative one is in the root namespace, as in ROS 2 for a node in "/" (`Car1/lidar` is
    /Car1/lidar). Anything but a non-empty str is returned as it is, for the caller's own check to refuse. The
    recorder, replay, `topic info` and Node.resolve take names so (a Subscriber of a relative name never
    connected, and said nothing: a client probe, 21st session)."""
    if isinstance(topic, str) and topic and not topic.startswith("/"):
        return "/" + topic
    return topic


class Publisher:
    def __init__(self, node: "Node", topic: str, msg_type: str):
        self.node, self.topic, self.msg_type = node, topic, msg_type
        self._topic_b = topic.encode()
        self.next_seq = 0   # publish(renumber=True): this topic's own count, as msgs/README.md defines seq

    @property
    def subscribers(self) -> int:
        return self.node.pubs[self.topic].subscribers

    def publish(self, msg, renumber: bool = False) -> bool:
        """Stamp header.pub_time_ns, encode and send. False (and counted) if over the size limit.
        With no subscriber the message is not even encoded (ZeroMQ would drop it anyway); counted as `unheard`.
        renumber=True: header.seq becomes this topic's count of published messages (0, 1, 2, ...), for a
        derived topic whose messages carry their sources' seqs in `sources` (a seq copied from the scans
        made every frame the node skipped look like a message the bus lost; review, nineteenth session)."""
        if renumber:
            msg.header.seq = self.next_seq
            self.next_seq += 1
        msg.header.pub_time_ns = time.time_ns()
        if self.node.pubs[self.topic].subscribers <= 0 and not self.node.subscriptions_unsure:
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
        if time.monotonic() >= self.node._next_heartbeat:
            # a program that only publishes (never polls) still heartbeats: else the master lets it expire, and
            # its subscribers leave a publisher the master has not listed for GONE_S
            self.node._heartbeat()
        if len(payload) > stats.largest:
            stats.largest = len(payload)
        return True


class _SharedContext:
    """One ZeroMQ context per process and CURVE key directory, shared by its Nodes (rclpy has one default context
    too). A context costs an I/O thread and ~4 file descriptors: a program that opened one per Subscriber hit the
    default 1024-descriptor limit at ~145 of them, and libzmq then aborted the whole process (epoll.cpp). The CURVE
    authenticator (ZAP handler) belongs to the context, so it is shared with it. Keyed by pid as well: a context
    does not survive fork(). Destroyed when its last Node closes, so a closed program leaves no I/O thread."""
    _lock = threading.Lock()
    _entries: dict = {}   # (pid, key directory or None) -> [context, authenticator, nodes using it]

    @classmethod
    def acquire(cls, keys):
        key = (os.getpid(), str(keys.directory) if keys else None)
        with cls._lock:
            entry = cls._entries.get(key)
            if entry is None or entry[0].closed:
                ctx = zmq.Context()
                try:
                    auth = curve.start_authenticator(ctx, keys)
                except BaseException:
                    ctx.destroy(linger=0)
                    raise
                entry = cls._entries[key] = [ctx, auth, 0]
            elif entry[1] is not None:
                # the allow-list read again, as each node's own authenticator did: a key added or removed
                # since the context was made counts for the nodes made from now on (review, nineteenth session)
                entry[1].configure_curve(domain="*", location=str(keys.directory))
            entry[2] += 1
            return key, entry[0]

    @classmethod
    def nodes(cls) -> int:
        """Nodes of this process on a shared context."""
        pid = os.getpid()
        with cls._lock:
            return sum(e[2] for (p, _), e in cls._entries.items() if p == pid)

    @classmethod
    def release(cls, key) -> None:
        with cls._lock:
            entry = cls._entries.get(key)
            if entry is None:
                return
            entry[2] -= 1
            if entry[2] > 0:
                return
            del cls._entries[key]
        if entry[1] is not None:
            entry[1].stop()
        entry[0].destroy(linger=0)


def _descriptors():
    """(file descriptors open, soft limit) of this process, or None where that cannot be read (not Linux)."""
    try:
        import resource
        soft = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
        if soft == resource.RLIM_INFINITY:
            return None
        return len(os.listdir("/proc/self/fd")), soft
    except (OSError, ImportError, ValueError):
        return None


_LIMIT_RAISED = False


def _raise_descriptor_limit() -> None:
    """The soft limit on open files up to the hard one (at most 65,536), once per process, as Go's runtime and
    Ray do: each Node takes ~3 descriptors and each publisher it hears one more, and the usual soft default
    of 1,024 is a leftover of select(), which ZeroMQ does not use."""
    global _LIMIT_RAISED
    if _LIMIT_RAISED:
        return
    _LIMIT_RAISED = True
    try:
        import resource
        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        want = 65536 if hard == resource.RLIM_INFINITY else min(hard, 65536)
        if soft != resource.RLIM_INFINITY and soft < want:
            resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
    except (ImportError, ValueError, OSError):
        pass


def _out_of_descriptors(e: zmq.ZMQError) -> config.ConfigError:
    import resource
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    return config.ConfigError(f"cannot open another ZeroMQ socket: too many open files (limit {soft}, hard {hard}; "
                              f"close unused Subscribers/Nodes, or raise it with `ulimit -n`): {e}")


class Node:
    """One participant on the bus. Create publishers and subscriptions, then spin()."""

    def __init__(self, name: str, remaps: dict | None = None, master_uri: str | None = None):
        from .params import params_checked
        params_checked()   # launch --check: a node that did not stop after its checks stops before the bus
        self.name = name
        self.remaps = dict(remaps or {})
        self.id = f"{name}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.master_uri = config.master_uri(master_uri)   # a given URI is checked as the environment's is
        self.max_bytes = config.max_message_bytes()
        self._too_large: set = set()   # publisher endpoints already warned about (_check_size)
        self.keys = curve.load()  # None: no CURVE (the loopback default)
        self._created = time.monotonic()
        self._fd_checked = False
        self._first_beat, self._beats = None, 0          # heartbeats sent: "no master answers" counts these
        self._master_lost = False                         # "stopped answering" said (once, until it answers)
        self._unanswered_since = None                     # when the oldest unanswered heartbeat was sent
        _raise_descriptor_limit()
        room = _descriptors()
        if room is not None and room[1] - room[0] <= 2 * DESCRIPTOR_RESERVE + 2 * _SharedContext.nodes():
            # its sockets would open, but their connections (opened later by ZeroMQ's I/O thread, as are those of
            # the nodes made just before it: room for two each) would fail in silence
            raise _out_of_descriptors(zmq.ZMQError(errno.EMFILE))
        self._ctx_key, self.ctx = _SharedContext.acquire(self.keys)
        # a node dropped without close() gives its share of the context back when collected (its sockets close
        # themselves): else the context, its I/O thread and the descriptor check's count outlived it
        self._release = weakref.finalize(self, _SharedContext.release, self._ctx_key)
        self._release.atexit = False   # at exit a daemon thread may still poll: no destroy() under it
        self._sockets: list = []  # every socket this node opened on the shared context: closed by close()
        self.pubs: dict[str, PubStats] = {}
        self.subs: dict[str, SubStats] = {}
        self.endpoint: str | None = None
        self._pub_sock = None
        self._sub_sock = None     # derived (reliable) topics
        self._latest_sock = None  # sensor (latest-only) topics, small high-water mark
        self._connected: dict = {}  # socket -> endpoints it is connected to (left only with the socket, see above)
        self._ep_seen: dict = {}    # endpoint -> clock time the master last listed it for one of our subscriptions
        self._ep_key: dict = {}     # endpoint -> its CURVE public key (to connect a replacement socket)
        self._subscriptions: collections.Counter = collections.Counter()  # prefix bytes -> live subscriptions
        # True once a subscription was ignored at the cap (_on_subscription_events): the counts may then miss a
        # real subscriber, so messages are sent with a count of 0 too (libzmq still filters per connection)
        self.subscriptions_unsure = False
        self._key_of: dict[str, str | None] = {}  # received topic -> the subscription key it belongs to
        self.master_started_ns = None  # the master's start time: a change means it restarted
        self.master_errors = 0         # heartbeats the master refused
        try:
            self._master = self._master_socket()
        except BaseException:
            self._ctx_key = None
            self._release()
            raise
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
        """The topic's full name (full_name), then its remap."""
        topic = full_name(topic)
        return self.remaps.get(topic, topic)

    def _socket(self, kind):
        try:
            s = self.ctx.socket(kind)
        except zmq.ZMQError as e:
            if e.errno == errno.EMFILE:
                raise _out_of_descriptors(e) from None
            raise
        self._sockets.append(s)
        return s

    def _master_socket(self):
        s = self._socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.SNDHWM, 4)  # heartbeats to a dead master must not pile up
        curve.client(s, self.keys, curve.master_public(self.keys))
        s.connect(self.master_uri)
        return s

    def _check_topic(self, topic: str, table: dict, what: str) -> None:
        """The master's limits, at the call: a topic it refuses made it refuse the node's whole heartbeat, so
        the node's other topics got nothing either (review, nineteenth session)."""
        from .master import MAX_NAME, MAX_TOPICS
        if not isinstance(topic, str) or len(topic) > MAX_NAME:
            raise config.ConfigError(f"cannot {what} {str(topic)[:60]!r}...: a topic name has at most {MAX_NAME} "
                                     "characters")
        if topic not in table and len(table) >= MAX_TOPICS:
            raise config.ConfigError(f"cannot {what} {topic}: a node has at most {MAX_TOPICS} topics to {what}")

    def advertise(self, topic: str, msg_type: str) -> Publisher:
        topic = self.resolve(topic)
        self._check_topic(topic, self.pubs, "advertise")
        if msg_type not in msgs.types.MESSAGE_TYPES:
            raise config.ConfigError(f"cannot publish {topic}: unknown message type {msg_type!r}")
        hwm = LATEST_HWM if msg_type in SENSOR_TYPES else RELIABLE_HWM
        if self._pub_sock is not None and hwm > self._pub_sock.getsockopt(zmq.SNDHWM):
            self._pub_sock.setsockopt(zmq.SNDHWM, hwm)  # a derived topic too: connections from now on get more
        if self._pub_sock is None:
            s = self._socket(zmq.XPUB)
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.XPUB_VERBOSER, 1)  # every (un)subscribe reaches us: count subscribers per topic
            s.setsockopt(zmq.SNDHWM, hwm)
            curve.server(s, self.keys)
            host = config.bind_host()
            try:
                s.bind(f"tcp://{host}:0")
            except zmq.ZMQError as exc:
                # a traceback (exit 1) that the launcher respawned forever, for a typo in the environment (a fault
                # probe, 22nd session): a configuration error, said in one line; others (EMFILE) stay errors
                if exc.errno not in (errno.EADDRNOTAVAIL, errno.ENODEV, errno.EINVAL):
                    raise
                s.close(0)
                raise config.ConfigError(f"SOMV2V_BIND_HOST={host!r}: cannot bind a publisher there ({exc}); give an "
                                         f"address of this host (127.0.0.1, 0.0.0.0, ...)") from None
            port = s.getsockopt_string(zmq.LAST_ENDPOINT).rsplit(":", 1)[1]
            self.endpoint = f"tcp://{config.advertise_host()}:{port}"
            self._pub_sock = s
            self._poller.register(s, zmq.POLLIN)
        if topic not in self.pubs:
            self.pubs[topic] = PubStats(msg_type, subscribers=self._matching_subscriptions(topic))
        self._next_heartbeat = 0.0
        return Publisher(self, topic, msg_type)

    def _sub_socket(self, latest: bool):
        s = self._latest_sock if latest else self._sub_sock
        if s is None:
            s = self._socket(zmq.SUB)
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.MAXMSGSIZE, self.max_bytes + SIZE_SLACK)
            s.setsockopt(zmq.RCVHWM, LATEST_HWM if latest else RELIABLE_HWM)
            s.setsockopt(zmq.RECONNECT_IVL_MAX, RECONNECT_IVL_MAX_MS)
            self._connected[s] = set()
            self._poller.register(s, zmq.POLLIN)
            if latest:
                self._latest_sock = s
            else:
                self._sub_sock = s
        return s

    def subscribe(self, topic: str, msg_type: str | None, callback: Callable | None = None, latest: bool = False,
                  prefix: bool = False) -> str:
        """callback(topic, msg, recv_time_ns). msg_type None = accept any message type.
        latest=True: sensor topic, only the newest message per spin is delivered, the rest counted as dropped.
        prefix=True: every topic that starts with `topic` ("" = all), as a raw ZeroMQ SUB would."""
        topic = topic if prefix else self.resolve(topic)
        self._check_topic(topic, self.subs, "subscribe to")
        old = self.subs.get(topic)
        if old is not None and old.latest != latest:
            raise config.ConfigError(f"{topic}: subscribed twice, once with latest={old.latest}")
        if old is None:
            self._sub_socket(latest).setsockopt(zmq.SUBSCRIBE, topic.encode())
        self.subs[topic] = SubStats(msg_type, latest, callback, prefix)
        self._key_of.clear()
        self._next_heartbeat = 0.0
        return topic

    def count(self, key: str, n: int = 1) -> int:
        """Add n to the node counter `key` (shown by `somv2v topic list`); returns the new value."""
        self.counters[key] = self.counters.get(key, 0) + n
        return self.counters[key]

    def _match(self, topic: str) -> str | None:
        """The subscription key a received topic belongs to: the exact name, else the longest prefix subscription."""
        if topic in self._key_of:
            return self._key_of[topic]
        key = topic if topic in self.subs and not self.subs[topic].prefix else None
        if key is None:
            prefixes = [k for k, s in self.subs.items() if s.prefix and topic.startswith(k)]
            key = max(prefixes, key=len) if prefixes else None
        if len(self._key_of) < 10000:  # bounded: a publisher may invent topic names
            self._key_of[topic] = key
        return key

    def timer(self, period_s: float, fn: Callable) -> None:
        self._timers.append([period_s, time.monotonic() + period_s, fn])

    # ------------------------------------------------------------ master
    def _heartbeat(self) -> None:
        self._on_master_reply()   # replies that came while the node was busy: else a long frame looked like no master
        now0 = time.monotonic()
        if self._first_beat is None:
            self._first_beat = now0
        self._beats += 1
        # three heartbeats sent and 3 s since the first, not since the Node was made: scar makes its Node, then
        # loads its model and compiles for up to 18 s before its first poll, and was told "no master answers"
        # with the launcher's master up all along (a README probe, 22nd session)
        if (not self.master_seen and not self._fd_checked and self._beats > 3
                and now0 - self._first_beat > 3 * HEARTBEAT_S):
            self._fd_checked = True   # once: fast heartbeats of many unanswered nodes must not list /proc each
            # no reply yet: with the descriptors used up, the connection to the master itself never opened
            room = _descriptors()
            if room is not None and room[1] - room[0] <= DESCRIPTOR_RESERVE and not self.counters.get("no_descriptors"):
                self.count("no_descriptors")
                log.error("no answer from the master at %s, and %d of the %d file descriptors are in use: close "
                          "unused Subscribers/Nodes or raise `ulimit -n`", self.master_uri, room[0], room[1])
            else:
                # said once: `bag record` and `bag play` without a master ran on in silence and reported success
                # with nothing recorded or heard (a probe, 21st session); it is found later if it starts
                log.warning("no master answers at %s yet: nothing is connected until one does (start one with "
                            "`somv2v launch FILE` or `somv2v run master`, or set SOMV2V_MASTER_URI)", self.master_uri)
        elif (self.master_seen and not self._master_lost and self._unanswered_since is not None
              and now0 - self._unanswered_since > MASTER_LOST_S):
            # said once: a master that went away (the launch that started it ended) left the others silent, their
            # respawned nodes cut off (a fault probe, 22nd session); connections made stay
            self._master_lost = True
            log.warning("the master at %s has not answered for %.0f s: connections made stay, but new or respawned "
                        "publishers are not found until it is back", self.master_uri, now0 - self._unanswered_since)
        if self._unanswered_since is None:
            self._unanswered_since = now0   # the oldest heartbeat not answered yet (a busy node sent none)
        req = {"op": "heartbeat", "id": self.id, "node": self.name, "pid": os.getpid(), "host": socket.gethostname(),
               "endpoint": self.endpoint,
               "pubs": {t: _counters(p) for t, p in self.pubs.items()},
               "subs": {t: {**_counters(s), "publishers": len(s.endpoints)} for t, s in self.subs.items()},
               "counters": dict(self.counters)}
        if self.keys is not None and self.endpoint is not None:
            req["key"] = self.keys.public.decode()  # subscribers need it to reach our CURVE server
        try:
            self._master.send_multipart([b"", msgpack.packb(req, use_bin_type=True)], zmq.NOBLOCK)
        except zmq.Again:
            pass
        except (OverflowError, TypeError, ValueError) as exc:  # a counter a node program broke: say so, go on
            log.warning("heartbeat not sent: %s", msgs.codec.short(str(exc)))
        now = time.monotonic()
        # Fast heartbeats while an exact subscription has no publisher, or its topic went quiet (a
        # respawned publisher is then found at once).
        unresolved = any((not s.endpoints and not s.prefix) or (s.last_recv and now - s.last_recv > QUIET_S)
                         for s in self.subs.values())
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
                self._apply_master_reply(rep)
            except Exception as exc:  # a broken reply must not stop the data path
                log.warning("ignored a bad reply from the master: %s", msgs.codec.short(exc))

    def _apply_master_reply(self, rep: dict) -> None:
        self._unanswered_since = None
        if self._master_lost:
            self._master_lost = False
            log.info("the master at %s answers again", self.master_uri)
        if not rep.get("ok"):
            self.master_errors += 1
            if self.master_errors <= 3 or self.master_errors % MALFORMED_LOG_EVERY == 0:
                err = rep.get("error")   # the master's own sentence, whole (short() cut it mid-word), bounded
                log.warning("the master refused our heartbeat: %s",
                            err[:300] if isinstance(err, str) else msgs.codec.short(err))
            return
        if not self.master_seen:
            log.debug("master found at %s", self.master_uri)
        self.master_seen = True
        started = rep.get("started_ns")
        if started != self.master_started_ns and self.master_started_ns is not None:
            log.info("the master restarted; keeping every connection")
        self.master_started_ns = started
        # a fresh master has not heard every node yet: its lists may be short, so only add during the grace period
        settled = float(rep.get("uptime_s", 0.0)) >= float(rep.get("grace_s", 0.0))
        for key, pubs in (rep.get("publishers") or {}).items():
            st = self.subs.get(key)
            if st is None or not isinstance(pubs, list):
                continue
            want = {}
            for p in pubs:
                ep = p.get("endpoint") if isinstance(p, dict) else None
                if isinstance(ep, str) and ep.startswith(("tcp://", "ipc://")):
                    want[ep] = p.get("key")
                    self._check_size(key, st, p, ep)
            sock = self._sub_socket(st.latest)
            for ep, key_z85 in want.items():
                if ep not in self._connected[sock]:
                    if not self._descriptor_left(key, ep) or not self._connect(sock, ep, key_z85):
                        continue   # tried again with the master's next reply
                self._ep_seen[ep] = time.monotonic()
            # bookkeeping only (`publishers` in topic list, fast heartbeats): the socket stays connected. Only
            # endpoints actually connected: one skipped for want of descriptors made connected() say True
            have = {ep for ep in want if ep in self._connected[sock]}
            st.endpoints = have if settled else st.endpoints | have
            self._watch_publishers(key, st)
        if settled:
            self._leave_gone_publishers(time.monotonic())

    def _connect(self, sock, ep: str, key_z85) -> bool:
        """Connect a SUB socket to a publisher's endpoint (with its CURVE key); False, said, if it cannot."""
        try:
            curve.client(sock, self.keys, key_z85)
            sock.connect(ep)
        except (zmq.ZMQError, ValueError) as exc:
            log.warning("cannot connect to %s: %s", ep, exc)
            return False
        self._connected[sock].add(ep)
        self._ep_key[ep] = key_z85
        return True

    def _leave_gone_publishers(self, now: float) -> None:
        """Replace a SUB socket connected to a publisher the master has not listed for GONE_S by a fresh one
        connected to the others (the module doc says why not disconnect). What the old socket still held is
        lost, and counted from the seq gaps as dropped, as for any replaced connection."""
        for latest in (True, False):
            old = self._latest_sock if latest else self._sub_sock
            if old is None:
                continue
            gone = {ep for ep in self._connected[old] if now - self._ep_seen.get(ep, now) > GONE_S}
            if not gone:
                continue
            keep = self._connected.pop(old) - gone
            self._poller.unregister(old)
            old.close(linger=0)
            self._sockets.remove(old)
            if latest:
                self._latest_sock = None
            else:
                self._sub_sock = None
            new = self._sub_socket(latest)
            for key, st in self.subs.items():
                if st.latest == latest:
                    new.setsockopt(zmq.SUBSCRIBE, key.encode())
            for ep in keep:
                self._connect(new, ep, self._ep_key.get(ep))   # if not: found again with the master's next reply
            for ep in gone:
                self._ep_seen.pop(ep, None)
                self._ep_key.pop(ep, None)
            log.info("left %s: not listed by the master for %g s (its publisher has gone; its port may be another "
                     "process's next)", ", ".join(sorted(gone)), GONE_S)

    def _check_size(self, topic: str, st: SubStats, pub: dict, ep: str) -> None:
        """Warn (once a publisher) when a publisher's largest message is over what this process's sockets take:
        ZeroMQ drops the connection on each such message, so none of them arrives, and nothing else would say
        so (review, nineteenth session)."""
        largest = pub.get("largest")
        if not (isinstance(largest, int) and largest > self.max_bytes + SIZE_SLACK) or ep in self._too_large:
            return
        self._too_large.add(ep)
        st.too_large += 1
        log.warning("%s: %s sends messages of up to %d bytes, over this process's limit of %d "
                    "(SOMV2V_MAX_MESSAGE_BYTES): ZeroMQ drops the connection on each, so none of them arrives",
                    topic, pub.get("node") or ep, largest, self.max_bytes)

    def _descriptor_left(self, topic: str, ep: str) -> bool:
        """Room for one more TCP connection? ZeroMQ opens it in its I/O thread, and there running out of file
        descriptors only retries in silence: the Subscriber looked connected and received nothing (review,
        nineteenth session: 52 of 70 Subscribers under ulimit -n 256). Counted (no_descriptors) and logged."""
        room = _descriptors()
        if room is None or room[1] - room[0] > DESCRIPTOR_RESERVE:
            return True
        used, soft = room
        n = self.count("no_descriptors")
        if n <= 3 or n % MALFORMED_LOG_EVERY == 0:
            log.error("cannot connect to %s for %s: %d of the %d file descriptors in use; close unused "
                      "Subscribers/Nodes or raise `ulimit -n` (#%d)", ep, topic, used, soft, n)
        return False

    def _watch_publishers(self, topic: str, st: SubStats) -> None:
        if not st.several_publishers():
            st.several_since = None
            return
        now = time.monotonic()
        if st.several_since is None:
            st.several_since = now
        elif not st.several_warned and now - st.several_since >= SEVERAL_PUBLISHERS_WARN_S:
            st.several_warned = True
            log.warning("%s has %d publishers (%s): their messages interleave; every one is delivered%s",
                        topic, len(st.endpoints), ", ".join(sorted(st.endpoints)),
                        " (a latest-only topic keeps them all while this lasts)" if st.latest else "")

    # ------------------------------------------------------------ loop
    def _on_subscription_events(self) -> None:
        """Subscription events of our XPUB, at bounded cost: a fault probe (22nd session) froze channel_0 for good
        with ~100k distinct subscriptions from one raw peer (each event recounted every topic over every prefix:
        events x topics x prefixes, while the heartbeats stopped and the master dropped the node). Now an event
        updates only the topics its prefix covers, and at most SUB_EVENTS_PER_POLL are read a poll (the rest next
        time, after the node's own work). A prefix that covers one of our topics is always kept (there are at
        most as many as the topics' names have characters); one that covers none matters only to a topic
        advertised later, and past MAX_PREFIXES of those it is ignored, counted (`subscriptions_ignored`), and
        the node stops trusting its counts (subscriptions_unsure: it then sends with a count of 0 too, so a
        real subscriber that came during a flood is not starved; review, 22nd session)."""
        topics = None
        for _ in range(SUB_EVENTS_PER_POLL):
            try:
                ev = self._pub_sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return
            if not ev or ev[0] not in (0, 1):
                continue
            # ZeroMQ prefix semantics: a subscription to b"/links/" (or b"") covers every topic it starts
            prefix, delta = ev[1:], (1 if ev[0] == 1 else -1)
            n = self._subscriptions.get(prefix, 0)
            if n == 0 and delta < 0:
                continue      # the unsubscribe of one never counted (ignored at the cap, or forged)
            if topics is None:
                topics = [(t.encode(), p) for t, p in self.pubs.items()]
            if n == 0 and len(self._subscriptions) >= MAX_PREFIXES and not any(t.startswith(prefix) for t, _ in topics):
                self.subscriptions_unsure = True
                k = self.count("subscriptions_ignored")
                if k == 1 or k % 10_000 == 0:
                    log.warning("more than %d distinct subscriptions to this node's topics: ignoring the rest "
                                "(#%d; a misbehaving or hostile peer?)", MAX_PREFIXES, k)
                continue
            if n + delta:
                self._subscriptions[prefix] = n + delta
            else:
                del self._subscriptions[prefix]
            for t, p in topics:
                if t.startswith(prefix):
                    p.subscribers += delta

    def _matching_subscriptions(self, topic: str) -> int:
        t = topic.encode()
        return sum(n for prefix, n in self._subscriptions.items() if t.startswith(prefix))

    def _receive(self, sock, limit: int = 10000) -> list:
        """Drain one SUB socket (at most ``limit`` messages). Returns [(topic, key, payload, recv_ns)] in arrival
        order, latest-topics collapsed."""
        out: list = []
        latest_at: dict[str, int] = {}
        for _ in range(max(1, limit)):
            try:
                frames = sock.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            now = time.time_ns()
            topic = frames[0].bytes.decode(errors="replace")
            key = self._match(topic)
            if key is None:  # a prefix match of a longer topic name
                continue
            st = self.subs[key]
            st.received += 1  # everything that arrived, malformed included
            st.last_recv = time.monotonic()
            if len(frames) != 2:
                st.malformed += 1
                self._log_malformed(topic, st, f"{len(frames)} frames, expected 2")
                continue
            # a latest-only topic keeps its newest arrival, unless two publishers interleave on it: a stale
            # duplicate's arrival then replaced the live sensor's scan (review, nineteenth session: a second
            # /Car1/lidar publisher 30 s behind held Car1's links at 1.2 Hz); all are delivered, for the
            # node's stamp checks to sort out
            if st.latest and not st.several_publishers():
                if topic in latest_at:
                    st.replaced[topic] = st.replaced.get(topic, 0) + 1
                    out[latest_at[topic]] = None
                latest_at[topic] = len(out)
            out.append((topic, key, frames[1].buffer, now))
        return [i for i in out if i is not None]

    def _count_gap(self, topic: str, st: SubStats, msg) -> None:
        """dropped += the seq gap since this topic's last delivered message (a latest frame replaced in the
        drain is part of that gap). A seq that does not increase is a restarted publisher: start over,
        counting only the frames replaced just now."""
        replaced = st.replaced.pop(topic, 0)
        skipped = st.skipped.pop(topic, 0) if st.skipped else 0   # malformed ones in the gap: counted there
        seq = msg.header.seq
        last = st.last_seq.get(topic)
        if last is not None and last < seq <= last + MAX_SEQ_GAP and not st.several_publishers():
            st.dropped += max(0, seq - last - 1 - skipped)   # (two publishers' seqs interleave: not losses)
        else:
            st.dropped += replaced
        if len(st.last_seq) < 10000 or topic in st.last_seq:
            st.last_seq[topic] = seq

    def _log_malformed(self, topic, st, why) -> None:
        # a malformed message took a seq of its topic: the next good one's gap must not count it as lost too
        # (a client probe, 22nd session: `dropped` rose by every malformed message)
        if len(st.skipped) < 10000 or topic in st.skipped:   # bounded, as last_seq: random topics on a prefix
            st.skipped[topic] = st.skipped.get(topic, 0) + 1
        if st.reasons.should_log(st.malformed, why):
            log.warning("%s: skipped malformed message #%d: %s", topic, st.malformed, why)

    def decode(self, topic: str, payload, key: str | None = None):
        """Decode a payload of a subscribed topic; None (counted, logged) if malformed, whatever went wrong."""
        st = self.subs[key if key is not None else self._match(topic)]
        try:
            if st.prefix and st.type is not None:
                # a prefix with a type filters: "/links/" with ChannelState skips the ScattererMaps beside them
                # (review, nineteenth session: they were counted malformed, a warning every 100th)
                obj = msgs.codec.unpack(payload)
                kind = obj.get("_type") if isinstance(obj, dict) else None
                if kind != st.type and kind in msgs.types.MESSAGE_TYPES:
                    st.other_type += 1
                    return None
                return msgs.codec.from_wire(obj, st.type)
            return msgs.decode(payload, st.type)
        except Exception as exc:  # MessageError, or anything the codec did not foresee: never kill the node
            st.malformed += 1
            # the whole reason, up to a line: short() cut "LidarScan.points: shape [100, 4]: dim 1 is 4, expected 3"
            # before the shape (a client probe, 21st session); the codec already bounds the values it quotes
            why = str(exc)
            self._log_malformed(topic, st, why if len(why) <= 300 else why[:297] + "...")
            return None

    def poll(self, timeout_s: float, max_items: int = 10000) -> list:
        """Wait up to timeout_s; return decoded [(topic, msg, recv_ns)]; also runs heartbeats and timers.
        ``max_items``: read at most that many from each socket, the rest left in ZeroMQ's queues (whose high-water
        marks then hold back a lossless publisher, as `bag play -r 0`)."""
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
        for sock in (self._latest_sock, self._sub_sock):
            if sock is None or sock not in ready:
                continue
            for topic, key, payload, recv_ns in self._receive(sock, max_items):
                msg = self.decode(topic, payload, key)
                if msg is not None:
                    self._count_gap(topic, self.subs[key], msg)
                    items.append((topic, (msg, bytes(payload)) if self.keep_raw else msg, recv_ns))
        now = time.monotonic()
        for t in self._timers:
            if now >= t[1]:
                t[1] = max(t[1] + t[0], now)  # no burst of catch-up calls after a stall
                t[2]()
        return items

    def spin_once(self, timeout_s: float = 0.1) -> None:
        for topic, msg, recv_ns in self.poll(timeout_s):
            cb = self.subs[self._match(topic)].callback
            if cb is not None:
                cb(topic, msg, recv_ns)

    def spin(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        while not (self.stopped or should_stop()):
            self.spin_once(0.1)

    def wait_for_subscribers(self, topics=None, timeout_s: float = 30.0, should_stop=lambda: False,
                             counts: dict | None = None) -> bool:
        """Block (spinning) until every published topic has a subscriber (``counts``: at least that many
        for the topics it names, e.g. every scar worker that needs a vehicle's scans); False on timeout."""
        topics = [self.resolve(t) for t in topics] if topics else list(self.pubs)
        need = {t: 1 for t in topics}
        need.update({self.resolve(t): int(n) for t, n in (counts or {}).items() if self.resolve(t) in self.pubs})

        def ok():
            return all(self.pubs[t].subscribers >= n for t, n in need.items())
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not should_stop():
            if ok():
                return True
            self.spin_once(0.02)
        return ok()

    def close(self) -> None:
        if self._ctx_key is None:
            return
        self.stopped = True
        if self._pub_sock is not None:
            self._pub_sock.close(linger=200)  # let what was just published leave (bounded)
        try:
            self._master.send_multipart([b"", msgpack.packb({"op": "bye", "id": self.id})], zmq.NOBLOCK)
            self._master.close(linger=100)  # let the bye leave; bounded if the master is gone
        except zmq.ZMQError:
            pass
        for s in self._sockets:
            if not s.closed:
                s.close(linger=0)
        self._ctx_key = None
        self._release()  # once (a finalizer runs at most once); the context goes with the process's last node

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
