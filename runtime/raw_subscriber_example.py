"""Subscribe to ChannelState with nothing but pyzmq + msgpack (+ numpy for the arrays).

    python runtime/raw_subscriber_example.py /links/Car1-Car2/channel [count]

This is what a program in another language does (docs/streaming.md, msgs/README.md):
1. ask the master (REQ socket at SOMV2V_MASTER_URI) for the node list: {"op": "list"};
2. connect a SUB socket to the endpoint of every node that publishes the topic;
3. each message is two frames [topic, msgpack map]; arrays are {dtype, shape, data}.
It does not import somv2v.
"""
import json
import os
import sys
import time

import msgpack
import numpy as np
import zmq


def array(a):
    """{dtype, shape, data} -> numpy array (no copy). '<c8' is interleaved float32 (re, im)."""
    return np.frombuffer(a["data"], dtype=np.dtype(a["dtype"])).reshape(a["shape"])


def find_publishers(ctx, master_uri, topic, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        req = ctx.socket(zmq.REQ)
        req.setsockopt(zmq.LINGER, 0)
        req.connect(master_uri)
        req.send(msgpack.packb({"op": "list"}))
        if req.poll(500):
            nodes = msgpack.unpackb(req.recv())["nodes"]
            eps = [n["endpoint"] for n in nodes if topic in (n.get("pubs") or {})]
            if eps:
                req.close()
                return eps
        req.close()
        time.sleep(0.2)
    raise SystemExit(f"no publisher of {topic} at {master_uri}")


def main():
    topic = sys.argv[1] if len(sys.argv) > 1 else "/links/Car1-Car2/channel"
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    master_uri = os.environ.get("SOMV2V_MASTER_URI", "tcp://127.0.0.1:11511")
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    for ep in find_publishers(ctx, master_uri, topic):
        sub.connect(ep)
    sub.setsockopt(zmq.SUBSCRIBE, topic.encode())
    print("ready", flush=True)
    n = 0
    while count == 0 or n < count:
        frame_topic, payload = sub.recv_multipart()
        if frame_topic != topic.encode():
            continue  # a longer topic with the same prefix
        m = msgpack.unpackb(payload)
        # `_v` must be the integer 1: in Python True == 1 == 1.0, which the spec says to reject
        v = m.get("_v")
        if m.get("_schema") != "somv2v" or type(v) is not int or v != 1 or m.get("_type") != "ChannelState":
            print(f"skipping a message of schema {m.get('_schema')} v{m.get('_v')} {m.get('_type')}", file=sys.stderr)
            continue
        gain = array(m["gain"])
        latency_ms = (time.time_ns() - min(s["pub_time_ns"] for s in m["sources"])) / 1e6
        print(json.dumps({"link": m["link"], "stamp_ns": m["header"]["stamp_ns"], "paths": int(gain.size),
                          "power": float(np.sum(np.abs(gain) ** 2)), "kinds": array(m["kind"]).tolist(),
                          "summary": m["summary"], "latency_ms": latency_ms}), flush=True)
        n += 1
    ctx.destroy(0)


if __name__ == "__main__":
    main()
