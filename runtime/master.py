"""The master: the well-known registry at SOMV2V_MASTER_URI (like a ROS master).

Nodes send a heartbeat every second with what they publish (topic, type, endpoint) and
subscribe to, and their counters. The master answers each heartbeat with the publisher
endpoints of the node's subscribed topics (a subscription with `"prefix": true` gets every
topic that starts with it), so subscribers find publishers that start (or respawn on a
new port) later. A node silent for EXPIRY_S is dropped from the lists; subscribers do
not disconnect from it (runtime/transport.py). It carries no data: messages go
publisher -> subscriber directly.

Every reply carries `started_ns` (the master's start, wall clock), `uptime_s` and
`grace_s`: for its first GRACE_S seconds a fresh master has not heard every node, so
nodes only add what it lists and remove nothing.

Heartbeats are validated (validate_heartbeat); a bad one gets {"ok": false, "error"}
and is counted in `stats` (ping and list show them).

Protocol (ROUTER; clients use DEALER or REQ, one msgpack map per request):
  {"op": "heartbeat", "id", "node", "pid", "host", "endpoint", "pubs": {topic: {...}}, "subs": {topic: {...}}}
      -> {"ok": true, "publishers": {topic: [{"node", "endpoint", "type", "key", "largest"}]}, "started_ns", ...}
  {"op": "bye", "id"}       -> {"ok": true}
  {"op": "list"}            -> {"ok": true, "nodes": [heartbeat maps + "age_s"], "stats": {...}}
  {"op": "ping"}            -> {"ok": true, "pid": master pid, "stats": {...}}
  {"op": "claim", "id", "names": [node names], "pid", "host"}
      -> {"ok": true} or {"ok": false, "clash": [names], "error"}: a launch reserves its node names before it
         starts them (Registry.claim); "unclaim" with the same id drops the reservation. A launch that starts
         the master hands it its claim (SOMV2V_MASTER_CLAIM), held before the first request is answered.
"""
from __future__ import annotations

import bisect
import collections
import itertools
import json
import logging
import os
import re
import socket
import time

import msgpack
import zmq

from . import config, curve

log = logging.getLogger("master")
EXPIRY_S = 3.0
GRACE_S = EXPIRY_S  # every live node heartbeats (1 s) well within this
MAX_NAME = 200
MAX_TOPICS = 4096
CLAIM_S = 60.0      # a launch's reservation of its node names lasts until they have all registered, or this long
STARTER_CLAIM_ENV = "SOMV2V_MASTER_CLAIM"   # the claim of the launch that starts this master (_starter_claim)


class HeartbeatError(ValueError):
    pass


def _word(value, what, required=True):
    if value is None and not required:
        return
    if not isinstance(value, str) or not value or len(value) > MAX_NAME:
        raise HeartbeatError(f"{what} should be a non-empty string of at most {MAX_NAME} characters, "
                             f"got {type(value).__name__}")


def _count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2 ** 63


def _stats(info: dict, what: str) -> None:
    """A topic's row: `type` a name (or None: any), flags bool, every other field a count (review, nineteenth
    session: a heartbeat with "sent": null was accepted, and `somv2v topic list` then crashed for everyone)."""
    for k, v in info.items():
        if k == "type":
            if v is not None:
                _word(v, f"{what} type")
        elif isinstance(v, bool):
            continue
        elif not _count(v):
            raise HeartbeatError(f"{what} {k} should be a non-negative int, got {type(v).__name__}")


_TCP = re.compile(rf"tcp://({config.HOST_RE.pattern}):([0-9]{{1,5}})")


def _endpoint_ok(ep: str) -> bool:
    """tcp://HOST:PORT with a host name, IPv4 or [IPv6] address and a port 1-65535, or ipc:// and a path without
    control characters. "tcp://127.0.0.1:9;rm", "tcp://[::1" and port 99999 were taken, and every subscriber of
    the topic then tried them, warning of extra publishers for 20 s (a client review, 31st session)."""
    m = _TCP.fullmatch(ep)
    if m:
        return 1 <= int(m.group(2)) <= 65535
    return ep.startswith("ipc://") and len(ep) > 6 and all(c.isprintable() for c in ep)


def validate_heartbeat(req: dict) -> None:
    """Raise HeartbeatError naming the first field that is not what a node sends."""
    _word(req.get("id"), "id")
    _word(req.get("node"), "node")
    _word(req.get("host"), "host", required=False)
    pid = req.get("pid")
    if pid is not None and not _count(pid):
        raise HeartbeatError("pid should be a non-negative int (below 2^63)")
    ep = req.get("endpoint")
    if ep is not None and not (isinstance(ep, str) and len(ep) <= MAX_NAME and _endpoint_ok(ep)):
        raise HeartbeatError(f"endpoint should be tcp://HOST:PORT (PORT 1-65535) or ipc://PATH, got "
                             f"{ep[:60]!r}" if isinstance(ep, str) else f"endpoint should be a string, got "
                             f"{type(ep).__name__}")
    key = req.get("key")
    if key is not None and not (isinstance(key, str) and len(key) == 40):
        raise HeartbeatError("key should be a 40-character z85 CURVE public key")
    for field in ("pubs", "subs"):
        table = req.get(field, {})
        if table is None:
            continue
        if not isinstance(table, dict) or len(table) > MAX_TOPICS:
            raise HeartbeatError(f"{field} should be a map of topic -> map")
        for topic, info in table.items():
            if not isinstance(topic, str) or len(topic) > MAX_NAME or not isinstance(info, dict):
                raise HeartbeatError(f"{field} should be a map of topic -> map")
            _stats(info, f"{field}[{topic}]")
    counters = req.get("counters")
    if counters is not None:
        if not isinstance(counters, dict) or len(counters) > MAX_TOPICS:
            raise HeartbeatError("counters should be a map of name -> count")
        for k, v in counters.items():
            _word(k, "a counter's name")
            if not _count(v):
                raise HeartbeatError(f"counter {k} should be a non-negative int, got {type(v).__name__}")
    if req.get("pubs") and ep is None:
        raise HeartbeatError("a node that publishes needs an endpoint")


def pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError, TypeError):
        return True  # exists (not ours), or not a pid we can judge: keep it
    return True


def gone_here(rec: dict, host: str) -> bool:
    """A node's or launch's record of ``host`` whose process is provably gone (a killed launch: no bye)."""
    return rec.get("host") == host and isinstance(rec.get("pid"), int) and not pid_alive(rec["pid"])


def _publisher_entry(rec: dict, topic: str) -> dict:
    info = rec["pubs"][topic]
    entry = {"node": rec.get("node"), "endpoint": rec.get("endpoint"), "type": info.get("type")}
    if info.get("largest"):   # its largest message (bytes): a subscriber with a lower limit warns
        entry["largest"] = info["largest"]
    if rec.get("key"):
        entry["key"] = rec["key"]
    return entry


class Registry:
    """Pure state of the master: node records keyed by node id."""

    def __init__(self, now: float = 0.0, host: str | None = None):
        self.nodes: dict[str, dict] = {}
        self.started = now
        self.started_ns = time.time_ns()
        self.host = host or socket.gethostname()
        self.stats: collections.Counter = collections.Counter()  # requests, rejected heartbeats, ... by kind
        self.claims: dict[str, dict] = {}   # launch id -> {"names": set still to register, "pid", "host", "_at"}
        self._index = None   # _topic_index's, until a node comes, goes or changes its topics

    def expire(self, now: float) -> None:
        for nid in [n for n, rec in self.nodes.items() if now - rec["_seen"] > EXPIRY_S]:
            log.info("node %s (pid %s) timed out", self.nodes[nid].get("node"), self.nodes[nid].get("pid"))
            del self.nodes[nid]
            self._index = None
        for cid in [c for c, rec in self.claims.items() if now - rec["_at"] > CLAIM_S or not self._alive(rec)]:
            del self.claims[cid]

    def _alive(self, rec: dict) -> bool:
        """False only for a record of this host whose process is provably gone (a killed launch or node)."""
        return not gone_here(rec, self.host)

    def claim(self, req: dict, now: float) -> dict:
        """Reserve a launch's node names, atomically (the master handles one request at a time). Two launches
        started at the same instant both found no master, or no node of the other yet, and both ran their graph
        on one master (a fault probe, 22nd session: the duplicate-name check read the node list before the other
        launch's nodes had registered). A name clashes with a live node of another process and with another
        live launch's reservation; a reservation ends when all its names have registered, when its launcher's
        process is gone (this host), on "unclaim", or after CLAIM_S."""
        cid, names = req.get("id"), req.get("names")
        if not (isinstance(cid, str) and 0 < len(cid) <= MAX_NAME and isinstance(names, list) and len(names) <= 1024
                and all(isinstance(n, str) and 0 < len(n) <= MAX_NAME for n in names)):
            self.stats["bad_requests"] += 1
            return {"ok": False, "error": "claim needs an id and a list of node names"}
        self.expire(now)
        live = {rec.get("node") for rec in self.nodes.values() if self._alive(rec)}
        clash = set(names) & live
        reserved = []
        for other_id, other in self.claims.items():
            theirs = set(names) & other["names"] if other_id != cid else set()
            if theirs:
                reserved.append(f"pid {other.get('pid')} on {other.get('host')}, for {CLAIM_S - (now - other['_at']):.0f} "
                                f"s more unless its nodes register")
                clash |= theirs
        if clash:
            clash = sorted(clash)
            why = f"{', '.join(clash)} already run"
            if reserved:
                why += f", or are being started by another launch ({'; '.join(reserved)})"
            return {"ok": False, "clash": clash, "error": why}
        self.claims[cid] = {"names": set(names), "pid": req.get("pid"), "host": req.get("host"), "_at": now}
        return {"ok": True}

    def _topic_index(self) -> tuple[dict, list]:
        """({topic: [(node position, topic position, node id)] in node order}, sorted topics), rebuilt only after
        a node came, went or changed its topics. publishers() walked every published topic for every subscription
        of every heartbeat: a few clients within the 4,096-topic limit stalled the master for seconds a heartbeat,
        and the launcher killed it again and again (a client review, 31st session)."""
        if self._index is None:
            by_topic: dict[str, list] = {}
            for n, (nid, rec) in enumerate(self.nodes.items()):
                for k, topic in enumerate(rec.get("pubs") or {}):
                    by_topic.setdefault(topic, []).append((n, k, nid))
            self._index = (by_topic, sorted(by_topic))
        return self._index

    def publishers(self, subs) -> dict:
        """subscription key -> publishers. `subs` is a list of exact topics or the heartbeat's subs map,
        whose entries with "prefix": true match every topic that starts with the key (ZeroMQ semantics). Each
        endpoint once a key, with the first of its matching topics in node order (and topic order in a node)."""
        if isinstance(subs, dict):
            keys = {t: bool(isinstance(i, dict) and i.get("prefix")) for t, i in subs.items()}
        else:
            keys = {t: False for t in subs}
        by_topic, names = self._topic_index()
        out: dict[str, list] = {t: [] for t in keys}
        for key, is_prefix in keys.items():
            if is_prefix:   # the topics that start with the key: one run of the sorted names
                run = itertools.takewhile(lambda t: t.startswith(key), names[bisect.bisect_left(names, key):])
                hits = sorted((n, k, nid, t) for t in run for n, k, nid in by_topic[t])
            else:
                hits = [(n, k, nid, key) for n, k, nid in by_topic.get(key, ())]
            seen = set()
            for _, _, nid, topic in hits:
                rec = self.nodes[nid]
                if rec.get("endpoint") not in seen:
                    seen.add(rec.get("endpoint"))
                    out[key].append(_publisher_entry(rec, topic))
        return out

    def _replaces(self, old: dict, new: dict) -> bool:
        """A respawned node replaces its predecessor at once only when that one is provably dead: same name,
        same host as the master (else the pid cannot be checked), and no such process any more."""
        return (old.get("node") == new.get("node") and new.get("host") == self.host
                and old.get("pid") != new.get("pid") and gone_here(old, self.host))

    def _times(self, now: float) -> dict:
        return {"started_ns": self.started_ns, "uptime_s": now - self.started, "grace_s": GRACE_S}

    def handle(self, req: dict, now: float) -> dict:
        op = req.get("op") if isinstance(req, dict) else None
        self.stats["requests"] += 1
        if op == "heartbeat":
            try:
                validate_heartbeat(req)
            except HeartbeatError as exc:
                self.stats["rejected_heartbeats"] += 1
                if self.stats["rejected_heartbeats"] <= 3 or self.stats["rejected_heartbeats"] % 100 == 0:
                    log.warning("refused heartbeat #%d: %s", self.stats["rejected_heartbeats"], exc)
                return {"ok": False, "error": f"bad heartbeat: {exc}", **self._times(now)}
            nid = req["id"]
            if nid not in self.nodes:
                log.info("node %s (pid %s) registered", req.get("node"), req.get("pid"))
                for old in [n for n, r in self.nodes.items() if self._replaces(r, req)]:
                    log.info("node %s: pid %s is gone; replaced by pid %s", req["node"], self.nodes[old].get("pid"),
                             req.get("pid"))
                    del self.nodes[old]
                    self._index = None
                for cid in list(self.claims):       # a reserved name has come: its reservation has served
                    self.claims[cid]["names"].discard(req.get("node"))
                    if not self.claims[cid]["names"]:
                        del self.claims[cid]
            rec = dict(req)
            rec["_seen"] = now
            before = self.nodes.get(nid)
            if before is None or list(before.get("pubs") or {}) != list(rec.get("pubs") or {}):
                self._index = None
            self.nodes[nid] = rec
            return {"ok": True, "publishers": self.publishers(req.get("subs") or {}), **self._times(now)}
        if op == "bye":
            rec = self.nodes.pop(str(req.get("id")), None)
            if rec:
                self._index = None
                log.info("node %s (pid %s) left", rec.get("node"), rec.get("pid"))
            return {"ok": True}
        if op == "list":
            nodes = []
            for rec in self.nodes.values():
                r = {k: v for k, v in rec.items() if not k.startswith("_") and k != "op"}
                r["age_s"] = now - rec["_seen"]
                nodes.append(r)
            return {"ok": True, "nodes": nodes, "stats": dict(self.stats), **self._times(now)}
        if op == "claim":
            return self.claim(req, now)
        if op == "unclaim":
            self.claims.pop(str(req.get("id")), None)
            return {"ok": True}
        if op == "ping":
            return {"ok": True, "pid": os.getpid(), "stats": dict(self.stats), **self._times(now)}
        self.stats["bad_requests"] += 1
        return {"ok": False, "error": f"unknown op {str(op)[:40]!r}"}


def _starter_claim(reg: Registry) -> None:
    """Reserve the names of the launch that started this master before the master answers anyone
    (SOMV2V_MASTER_CLAIM, a claim request as JSON, set by the launcher on its master only).

    Why: the launch that started the master claimed its names only once its ping was answered, and a
    second launch of the graph that found the master up in that gap claimed first. The starter was then
    refused, and its shutdown took the master the other graph was using (down 6 s until the other
    launch started one: CI, 24th session, and a reproduction in tests/test_launch.py)."""
    raw = os.environ.get(STARTER_CLAIM_ENV)
    if not raw:
        return
    try:
        req = json.loads(raw)
        rep = reg.claim({**req, "op": "claim"}, time.monotonic()) if isinstance(req, dict) else {"ok": False}
    except ValueError:
        rep = {"ok": False}
    if not rep.get("ok"):
        log.warning("%s is not a claim of node names; ignored", STARTER_CLAIM_ENV)


def serve(uri: str | None = None, should_stop=lambda: False) -> None:
    uri = uri or config.master_uri()
    keys = curve.load(curve.MASTER_NAME)
    ctx = zmq.Context()
    auth = curve.start_authenticator(ctx, keys)
    sock = ctx.socket(zmq.ROUTER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.MAXMSGSIZE, 1 << 20)  # heartbeats are small; refuse anything huge
    curve.server(sock, keys)
    try:
        sock.bind(uri)
    except zmq.ZMQError as exc:
        if auth is not None:
            auth.stop()
        ctx.destroy(linger=0)
        raise config.ConfigError(f"cannot bind the master at {uri}: {exc} (is another master running?)") from None
    log.info("master at %s (pid %d)%s", uri, os.getpid(), " with CURVE" if keys else "")
    reg = Registry(time.monotonic())
    _starter_claim(reg)
    try:
        while not should_stop():
            if sock.poll(200):
                while True:
                    try:
                        frames = sock.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    ident, body = frames[0], frames[-1]
                    try:
                        req = msgpack.unpackb(body, raw=False, max_array_len=1024, max_map_len=MAX_TOPICS,
                                              max_str_len=4096, max_bin_len=0, max_ext_len=0)
                        rep = reg.handle(req, time.monotonic())
                    except Exception as exc:  # a bad request must not take the master down
                        reg.stats["bad_requests"] += 1
                        rep = {"ok": False, "error": f"bad request: {type(exc).__name__}: {str(exc)[:200]}"}
                    # echo the envelope (REQ clients send an empty delimiter frame)
                    sock.send_multipart([ident, *frames[1:-1], msgpack.packb(rep, use_bin_type=True)])
            reg.expire(time.monotonic())
    finally:
        if auth is not None:
            auth.stop()
        ctx.destroy(linger=0)


def request(req: dict, uri: str | None = None, timeout_ms: int = 500) -> dict | None:
    """One request to the master from a tool; None if no master answers in time."""
    uri = uri or config.master_uri()
    keys = curve.load()
    ctx = zmq.Context.instance()
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    try:
        curve.client(sock, keys, curve.master_public(keys))
        sock.connect(uri)
        sock.send(msgpack.packb(req, use_bin_type=True))
        if not sock.poll(timeout_ms):
            return None
        return msgpack.unpackb(sock.recv(), raw=False)
    finally:
        sock.close(0)


def is_running(uri: str | None = None, timeout_ms: int = 300) -> bool:
    rep = request({"op": "ping"}, uri, timeout_ms)
    return bool(rep and rep.get("ok"))


def require_master(uri: str | None = None) -> dict:
    """The master's node list, or a clear error saying how to start one."""
    uri = uri or config.master_uri()
    rep = request({"op": "list"}, uri)
    if rep is None:
        # a master under CURVE does not answer a tool without keys or with a key it does not allow: the tool was
        # told only to start one (a client probe, 23rd session)
        hint = ("; if the master requires CURVE, set SOMV2V_CURVE_KEYS" if curve.key_dir() is None else
                f"; if the master requires CURVE, check that SOMV2V_CURVE_KEYS={curve.key_dir()} holds its public "
                f"key and a pair it allows (SOMV2V_CURVE_NAME, default node)")
        raise config.ConfigError(f"no master answers at {uri} (start one with `somv2v launch FILE` or "
                                 f"`somv2v run master`, or set SOMV2V_MASTER_URI{hint})")
    return rep


def main(params: dict, remaps: dict, name: str, should_stop) -> None:
    from .params import check_known, params_checked
    check_known(params, {"uri"}, name)
    # the URI checked as SOMV2V_MASTER_URI is (`uri:=5` ended in pyzmq's TypeError traceback: a CLI probe, 23rd
    # session), and `launch --check` stops here: it started a real master, which the check then waited on for 120 s
    uri = config.master_uri(params.get("uri"))
    params_checked()
    serve(uri, should_stop)
