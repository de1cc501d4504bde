"""Publish LidarScans with nothing but pyzmq + msgpack (+ numpy): a sensor driver in another language.

    python runtime/raw_publisher_example.py Car1 [count] [rate_hz]

What a publisher does (docs/streaming.md "Publishing from your own process", msgs/README.md):
1. bind an XPUB socket (ZeroMQ picks the port) and find its endpoint;
2. tell the master (ROUTER at SOMV2V_MASTER_URI) about it with a heartbeat every second: which topics it
   publishes and their types; a node unheard for 3 s is dropped from the master's lists;
3. send each message as two frames [topic, msgpack map], `header.seq` +1 per message of a topic,
   `header.pub_time_ns` = wall clock at sending;
4. say {"op": "bye"} on the way out.
It does not import somv2v. The cloud here is a ring of points around the sensor; a driver sends its sweep.
"""
import os
import socket
import sys
import time
import uuid

import msgpack
import numpy as np
import zmq


def array(a: np.ndarray, dtype: str) -> dict:
    a = np.ascontiguousarray(a, dtype=np.dtype(dtype))   # C order, little-endian: what the spec asks
    return {"dtype": dtype, "shape": list(a.shape), "data": a.tobytes()}


def lidar_scan(vehicle: str, seq: int, stamp_ns: int, pose, velocity, points) -> bytes:
    return msgpack.packb({
        "_schema": "somv2v", "_v": 1, "_type": "LidarScan",
        "header": {"stamp_ns": stamp_ns, "seq": seq, "frame_id": vehicle, "pub_time_ns": time.time_ns()},
        "vehicle": vehicle, "snapshot": seq,
        "pose": array(pose, "<f8"), "velocity": array(velocity, "<f8"), "points": array(points, "<f4"),
    }, use_bin_type=True)


class Master:
    """The heartbeat: one msgpack map on a DEALER socket, answered by the master with {"ok": ...}."""

    def __init__(self, ctx, uri: str, node: str, endpoint: str, pubs: dict):
        self.sock = ctx.socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(uri)
        self.beat = {"op": "heartbeat", "id": uuid.uuid4().hex, "node": node, "pid": os.getpid(),
                     "host": socket.gethostname(), "endpoint": endpoint, "pubs": pubs, "subs": {}}
        self.next = 0.0

    def maybe_beat(self, sent: dict) -> None:
        now = time.monotonic()
        while self.sock.poll(0):           # drain replies; a refusal says which field is wrong
            rep = msgpack.unpackb(self.sock.recv_multipart()[-1])
            if not rep.get("ok"):
                print(f"master refused the heartbeat: {rep.get('error')}", file=sys.stderr)
        if now >= self.next:
            for topic, n in sent.items():
                self.beat["pubs"][topic]["sent"] = n
            self.sock.send_multipart([b"", msgpack.packb(self.beat)])
            self.next = now + 1.0

    def bye(self) -> None:
        self.sock.send_multipart([b"", msgpack.packb({"op": "bye", "id": self.beat["id"]})])


def main():
    vehicle = sys.argv[1] if len(sys.argv) > 1 else "Car1"
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    rate_hz = float(sys.argv[3]) if len(sys.argv) > 3 else 10.0
    topic = f"/{vehicle}/lidar"
    ctx = zmq.Context()
    pub = ctx.socket(zmq.XPUB)
    pub.setsockopt(zmq.LINGER, 0)
    pub.bind("tcp://127.0.0.1:0")
    endpoint = pub.getsockopt_string(zmq.LAST_ENDPOINT)
    master = Master(ctx, os.environ.get("SOMV2V_MASTER_URI", "tcp://127.0.0.1:11511"), f"raw_{vehicle}",
                    endpoint, {topic: {"type": "LidarScan", "sent": 0}})
    angles = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    ring = np.c_[10 * np.cos(angles), 10 * np.sin(angles), np.full(angles.size, 0.5)]
    period_ns = int(round(1e9 / rate_hz))
    subscribed, seq, last_tick = False, 0, None
    print("ready", endpoint, flush=True)
    try:
        while count == 0 or seq < count:
            master.maybe_beat({topic: seq})
            while pub.poll(0):                 # XPUB: subscription frames, b"\x01" + prefix
                subscribed |= pub.recv()[:1] == b"\x01"
            # the sweep's stamp on the frame clock, the wall clock's multiple of the period: scar pairs the scans
            # of different vehicles whose stamps are within sync_tolerance_ms (25), so sensors of one frame must
            # be stamped on one clock (two of these, started at any time, share every tick)
            tick = time.time_ns() // period_ns * period_ns
            if tick == last_tick or not subscribed:
                time.sleep(0.005)
                continue
            last_tick = tick
            x = 5.0 * seq / rate_hz           # driving east at 5 m/s
            pub.send_multipart([topic.encode(), lidar_scan(vehicle, seq, tick, [x, 0.0, 1.8, 0.0],
                                                           [5.0, 0.0, 0.0], ring)])
            seq += 1
        master.maybe_beat({topic: seq})
        time.sleep(0.2)                        # let the last messages leave
    finally:
        master.bye()
        ctx.destroy(0)


if __name__ == "__main__":
    main()
