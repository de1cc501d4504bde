"""The master answers a heartbeat's subscriptions from a topic index (a client review, 31st session).

publishers() walked every published topic for every subscription of every heartbeat: a few clients within the
4,096-topic limit of a node stalled the master for seconds a heartbeat (300-630 ms for one heartbeat of 4,096
subscriptions), and the launcher killed it as hung, again and again. The answers must be the ones the walk
gave, in the same order; `benchmarks/bench_master_heartbeat.py` measures the cost.
"""
import random

from runtime import master


def walk(reg, subs) -> dict:
    """The walk publishers() did before the index (every topic of every node against every key)."""
    keys = {t: bool(isinstance(i, dict) and i.get("prefix")) for t, i in subs.items()}
    out = {t: [] for t in keys}
    for rec in reg.nodes.values():
        for topic, info in (rec.get("pubs") or {}).items():
            entry = {"node": rec.get("node"), "endpoint": rec.get("endpoint"), "type": info.get("type")}
            if info.get("largest"):
                entry["largest"] = info["largest"]
            if rec.get("key"):
                entry["key"] = rec["key"]
            for key, is_prefix in keys.items():
                if topic == key or (is_prefix and topic.startswith(key)):
                    if not any(e["endpoint"] == entry["endpoint"] for e in out[key]):
                        out[key].append(entry)
    return out


def _beat(nid, node, endpoint, pubs, subs=None):
    return {"op": "heartbeat", "id": nid, "node": node, "pid": 1, "host": "elsewhere", "endpoint": endpoint,
            "pubs": pubs, "subs": subs or {}}


def test_the_index_gives_what_the_walk_gave_as_nodes_come_change_and_go():
    rng = random.Random(3)
    names = [f"/links/Car{a}-Car{b}/{k}" for a in range(1, 5) for b in range(1, 5) if a != b
             for k in ("density", "channel")] + ["/Car1/lidar", "/Car2/lidar", "/links", "/l"]
    types = ["ScattererMap", "ChannelState", "LidarScan"]
    reg = master.Registry()
    now = 0.0
    for step in range(300):
        now += 0.1
        nid = f"n{rng.randrange(12)}"
        op = rng.random()
        if op < 0.1:
            reg.handle({"op": "bye", "id": nid}, now)
        elif op < 0.15:
            now += 5.0          # everyone else times out at the next request
        else:
            pubs = {t: {"type": rng.choice(types), "sent": step, **({"largest": 100 + step} if rng.random() < .3 else {})}
                    for t in rng.sample(names, rng.randrange(0, 6))}
            endpoint = f"tcp://127.0.0.1:{5000 + rng.randrange(8)}"   # some nodes share an endpoint
            beat = _beat(nid, f"node{nid}", endpoint, pubs)
            if rng.random() < 0.3:
                beat["key"] = "k" * 40
            reg.handle(beat, now)
            reg.expire(now)
        subs = {t: {"type": None, **({"prefix": True} if rng.random() < 0.3 else {})} for t in rng.sample(names, 5)}
        subs[""] = {"prefix": True}
        subs["/links/"] = {"prefix": True}
        subs["/nobody"] = {}
        assert reg.publishers(subs) == walk(reg, subs), step


def test_a_heartbeat_with_an_endpoint_no_socket_can_have_is_refused():
    """Endpoints like tcp://127.0.0.1:9;rm, tcp://[::1 and a port of 99999 were registered, and every subscriber
    of the topic tried them (and warned of extra publishers for 20 s); a pid of 2^64 - 1 too."""
    reg = master.Registry()
    for ep in ("tcp://127.0.0.1:9;rm", "tcp://[::1", "tcp://host:99999", "tcp://host:0", "tcp://:5000", "ipc://",
               "tcp://a b:5000", "udp://host:5000", "ipc://x\n"):
        r = reg.handle(_beat("a", "pub", ep, {"/x": {"type": "LidarScan"}}), 0.0)
        assert not r["ok"] and "endpoint" in r["error"], ep
    r = reg.handle(dict(_beat("a", "pub", "tcp://127.0.0.1:5000", {}), pid=2 ** 64 - 1), 0.0)
    assert not r["ok"] and "pid" in r["error"]
    assert not reg.nodes
    for ep in ("tcp://127.0.0.1:5000", "tcp://[::1]:5000", "tcp://my-host.local:65535", "ipc:///tmp/somv2v/x.sock"):
        assert reg.handle(_beat("a", "pub", ep, {"/x": {"type": "LidarScan"}}), 0.0)["ok"], ep
