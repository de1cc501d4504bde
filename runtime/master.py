"""The master: the well-known registry at SOMV2V_MASTER_URI (like a ROS master).

Nodes send a heartbeat every second with what they publish (topic, type, endpoint) and
subscribe to, and their counters. The master answers each heartbeat with the publisher
endpoints of the node's subscribed topics, so subscribers find publishers that start
(or respawn on a new port) later. A node silent for EXPIRY_S is dropped. It carries no
data: messages go publisher -> subscriber directly.

Protocol (ROUTER; clients use DEALER or REQ, one msgpack map per request):
  {"op": "heartbeat", "id", "node", "pid", "host", "endpoint", "pubs": {topic: {...}}, "subs": {topic: {...}}}
      -> {"ok": true, "publishers": {topic: [{"node", "endpoint", "type"}]}}
  {"op": "bye", "id"}       -> {"ok": true}
  {"op": "list"}            -> {"ok": true, "nodes": [heartbeat maps + "age_s"]}
  {"op": "ping"}            -> {"ok": true, "pid": master pid}
"""
from __future__ import annotations

import logging
import os
import time

import msgpack
import zmq

from . import config

log = logging.getLogger("master")
EXPIRY_S = 3.0


class Registry:
    """Pure state of the master: node records keyed by node id."""

    def __init__(self):
        self.nodes: dict[str, dict] = {}

    def expire(self, now: float) -> None:
        for nid in [n for n, rec in self.nodes.items() if now - rec["_seen"] > EXPIRY_S]:
            log.info("node %s (pid %s) timed out", self.nodes[nid].get("node"), self.nodes[nid].get("pid"))
            del self.nodes[nid]

    def publishers(self, topics) -> dict:
        out: dict[str, list] = {t: [] for t in topics}
        for rec in self.nodes.values():
            for topic, info in rec.get("pubs", {}).items():
                if topic in out:
                    out[topic].append({"node": rec.get("node"), "endpoint": rec.get("endpoint"), "type": info.get("type")})
        return out

    def handle(self, req: dict, now: float) -> dict:
        op = req.get("op") if isinstance(req, dict) else None
        if op == "heartbeat":
            nid = str(req.get("id"))
            if nid not in self.nodes:
                log.info("node %s (pid %s) registered", req.get("node"), req.get("pid"))
                # a respawned node replaces its dead predecessor at once (as a ROS master does)
                for old in [n for n, r in self.nodes.items() if r.get("node") == req.get("node")]:
                    del self.nodes[old]
            rec = dict(req)
            rec["_seen"] = now
            self.nodes[nid] = rec
            return {"ok": True, "publishers": self.publishers(req.get("subs", {}) or {})}
        if op == "bye":
            rec = self.nodes.pop(str(req.get("id")), None)
            if rec:
                log.info("node %s (pid %s) left", rec.get("node"), rec.get("pid"))
            return {"ok": True}
        if op == "list":
            nodes = []
            for rec in self.nodes.values():
                r = {k: v for k, v in rec.items() if not k.startswith("_") and k != "op"}
                r["age_s"] = now - rec["_seen"]
                nodes.append(r)
            return {"ok": True, "nodes": nodes}
        if op == "ping":
            return {"ok": True, "pid": os.getpid()}
        return {"ok": False, "error": f"unknown op {op!r}"}


def serve(uri: str | None = None, should_stop=lambda: False) -> None:
    uri = uri or config.master_uri()
    ctx = zmq.Context()
    sock = ctx.socket(zmq.ROUTER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.MAXMSGSIZE, 1 << 20)  # heartbeats are small; refuse anything huge
    try:
        sock.bind(uri)
    except zmq.ZMQError as exc:
        ctx.destroy(linger=0)
        raise config.ConfigError(f"cannot bind the master at {uri}: {exc} (is another master running?)") from None
    log.info("master at %s (pid %d)", uri, os.getpid())
    reg = Registry()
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
                        req = msgpack.unpackb(body, raw=False)
                        rep = reg.handle(req, time.monotonic())
                    except Exception as exc:  # a bad request must not take the master down
                        rep = {"ok": False, "error": f"bad request: {exc}"}
                    # echo the envelope (REQ clients send an empty delimiter frame)
                    sock.send_multipart([ident, *frames[1:-1], msgpack.packb(rep, use_bin_type=True)])
            reg.expire(time.monotonic())
    finally:
        ctx.destroy(linger=0)


def request(req: dict, uri: str | None = None, timeout_ms: int = 500) -> dict | None:
    """One request to the master from a tool; None if no master answers in time."""
    uri = uri or config.master_uri()
    ctx = zmq.Context.instance()
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    try:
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
        raise config.ConfigError(f"no master answers at {uri} (start one with `somv2v launch FILE` or "
                                 f"`somv2v run master`, or set SOMV2V_MASTER_URI)")
    return rep


def main(params: dict, remaps: dict, name: str, should_stop) -> None:
    serve(params.get("uri"), should_stop)
