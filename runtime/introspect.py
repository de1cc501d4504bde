"""Pure helpers for the topic tools: aggregate the master's node list per topic, summarise messages."""
from __future__ import annotations

import dataclasses

import numpy as np


def _n(v) -> int:
    """A count from a node's heartbeat; 0 for anything else (the master checks them, an older one did not)."""
    return v if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else 0


def topics_table(nodes: list[dict]) -> dict[str, dict]:
    """topic -> {type, types, publisher_types, publishers, subscribers, sent, received, dropped, malformed,
    oversize}. ``types``: the distinct types its publishers advertise; ``type``: that type when they agree (else
    None: a rogue or misconfigured publisher of another type took the topic over, as the last one listed won,
    and the recorder then dropped every real message on it: a fault probe, 21st session); with no publisher,
    its subscribers' type. ``subscribers`` includes the nodes whose prefix subscription covers the topic, also
    named in ``prefix_subscribers`` (node -> prefix); their counters are the whole prefix's, on its own row."""
    out: dict[str, dict] = {}
    real = set()    # topics published or subscribed by their exact name (a prefix's own row is not a topic)

    def row(topic):
        return out.setdefault(topic, {"type": None, "types": [], "publisher_types": {}, "publishers": [],
                                      "subscribers": [], "sent": 0, "received": 0, "dropped": 0, "malformed": 0,
                                      "oversize": 0, "prefix_subscribers": {}})

    for n in nodes:
        for topic, p in (n.get("pubs") or {}).items():
            r = row(topic)
            ty = p.get("type") if isinstance(p.get("type"), str) else None
            if ty and ty not in r["types"]:
                r["types"].append(ty)
            r["publisher_types"][str(n.get("node"))] = ty
            r["type"] = r["types"][0] if len(r["types"]) == 1 else None
            r["publishers"].append(n.get("node"))
            real.add(topic)
            r["sent"] += _n(p.get("sent", 0))
            r["oversize"] += _n(p.get("oversize", 0))
        for topic, s in (n.get("subs") or {}).items():
            r = row(topic)
            if not r["types"]:
                r["type"] = r["type"] or (s.get("type") if isinstance(s.get("type"), str) else None)
            r["subscribers"].append(n.get("node"))
            for k in ("received", "dropped", "malformed"):
                r[k] += _n(s.get(k, 0))
            if not (s.get("prefix") is True and isinstance(topic, str)):
                real.add(topic)
    # a prefix subscriber is a subscriber of every topic it covers: it was only on the prefix's own row, and
    # `topic info` / the sub column of a topic it read said nobody (a client probe, 23rd session)
    for n in nodes:
        name = n.get("node")
        for topic in real:
            prefix = covering_prefix(n.get("subs"), topic)
            r = out[topic]
            if prefix is not None and name not in r["subscribers"]:
                r["subscribers"].append(name)
                r["prefix_subscribers"][str(name)] = prefix
    return dict(sorted(out.items()))


def covering_prefix(subs, topic: str) -> str | None:
    """The prefix subscription in a node's heartbeat ``subs`` that covers ``topic``: the longest, the one the
    node counts its messages under (transport.Node._match); None when none does."""
    keys = [k for k, c in (subs or {}).items()
            if isinstance(k, str) and isinstance(c, dict) and c.get("prefix") is True and topic.startswith(k)]
    return max(keys, key=len) if keys else None


def _fmt_array(a: np.ndarray, full: bool) -> str:
    if full:
        with np.printoptions(threshold=np.inf, linewidth=120):
            return f"{a.dtype.str}{list(a.shape)}\n{a}"
    flat = a.reshape(-1)
    head = ", ".join(f"{v:.4g}" if np.isrealobj(v) else f"{v:.3g}" for v in flat[:4])
    more = ", ..." if flat.size > 4 else ""
    return f"{a.dtype.str}{list(a.shape)} [{head}{more}]"


def describe(msg, full: bool = False, indent: str = "") -> str:
    """A readable, YAML-like view of a message: arrays as dtype[shape] and their first values."""
    lines = []
    items = dataclasses.asdict(msg).items() if dataclasses.is_dataclass(msg) else msg.items()
    for key, value in items:
        if isinstance(value, np.ndarray):
            lines.append(f"{indent}{key}: {_fmt_array(value, full)}")
        elif isinstance(value, dict):
            lines.append(f"{indent}{key}:")
            lines.append(describe(value, full, indent + "  "))
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            lines.append(f"{indent}{key}:")
            for v in value:
                lines.append(f"{indent}  - " + ", ".join(f"{k}: {x}" for k, x in v.items()))
        elif isinstance(value, float):
            lines.append(f"{indent}{key}: {value:.6g}")
        else:
            lines.append(f"{indent}{key}: {value}")
    return "\n".join(lines)


def latency_ms(msg, recv_ns: int) -> float:
    """End-to-end latency: receive time minus the earliest publication of the scans it came from."""
    sources = getattr(msg, "sources", None)
    t0 = min(s.pub_time_ns for s in sources) if sources else msg.header.pub_time_ns
    return (recv_ns - t0) / 1e6


def node_counters(nodes: list[dict]) -> dict[str, dict]:
    """node name -> its node-level counters (rejected, time_jumps, ...), for the nodes that keep any."""
    return {n.get("node"): dict(sorted(n["counters"].items())) for n in sorted(nodes, key=lambda n: str(n.get("node")))
            if n.get("counters")}
