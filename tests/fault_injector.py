"""A hostile neighbour on the somv2v bus, written from the documented protocol only (docs/streaming.md,
msgs/README.md): raw pyzmq + msgpack + numpy, no somv2v import. Used by tests/test_faults.py and
benchmarks/soak.py as a separate process.

    python tests/fault_injector.py --master tcp://127.0.0.1:11511 --frames 10000 [--seed 0] [--rate 800]

It registers with the master (heartbeat op), publishes on an XPUB socket of its own the six
/<vehicle>/lidar topics and the 18 /links/<link>/density topics, waits until the pipeline's
nodes subscribe, and then sends --frames fuzzed frames, about half malformed (random bytes,
truncated, bit flips, wrong version, wrong type, wrong frame count) and half well-formed but
hostile: stamps far in the future or the past, NaN / inf / 1e30 points and poses, empty,
sparse and degenerate clouds, a scan on another vehicle's topic, NaN density maps, maps asking
for millions of scatterers, one link's stamps walking ahead 0.9 s a map. It learns
the present stamp by subscribing to /Car1/lidar. It prints one JSON line with what it sent.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time

import msgpack
import numpy as np
import zmq

VEHICLES = ["Car1", "Car2", "Car3", "Car4", "Car5", "Car6"]
S = 1_000_000_000


def links():
    groups = [["Car1", "Car2", "Car3"], ["Car4", "Car5", "Car6"]]
    out = [f"{a}-{b}" for g in groups for a in g for b in g if a != b]
    out += [f"{a}-{b}" for a, b in (("Car1", "Car4"), ("Car2", "Car5"), ("Car3", "Car6"))]
    out += [f"{b}-{a}" for a, b in (("Car1", "Car4"), ("Car2", "Car5"), ("Car3", "Car6"))]
    return out


def arr(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.str if a.dtype.kind != "u" else "|u1", "shape": list(a.shape), "data": a.tobytes()}


def header(stamp, seq, frame_id):
    return {"stamp_ns": int(stamp), "seq": int(seq), "frame_id": frame_id, "pub_time_ns": time.time_ns()}


def lidar_scan(vehicle, stamp, seq, points, pose=None, velocity=None) -> dict:
    return {"_schema": "somv2v", "_v": 1, "_type": "LidarScan", "header": header(stamp, seq, vehicle),
            "vehicle": vehicle, "snapshot": int(seq),
            "pose": arr(np.asarray(pose if pose is not None else [0.0, 0.0, 1.8, 0.0], "<f8")),
            "velocity": arr(np.asarray(velocity if velocity is not None else [5.0, 0.0, 0.0], "<f8")),
            "points": arr(np.asarray(points, "<f4").reshape(-1, 3))}


def density_map(link, stamp, seq, density, box=(-50.0, -10.0, 50.0, 10.0)) -> dict:
    """A well-formed ScattererMap: the shapes the channel node takes (80 x 80 feature maps), so that what
    it rejects is the content or the stamp under test (3 x 4 x 4 maps were all rejected for their shape)."""
    tx, rx = link.split("-")
    src = [{"vehicle": v, "stamp_ns": int(stamp), "seq": int(seq), "pub_time_ns": time.time_ns()} for v in (tx, rx)]
    return {"_schema": "somv2v", "_v": 1, "_type": "ScattererMap", "header": header(stamp, seq, "world"),
            "link": link, "tx": tx, "rx": rx, "density": arr(np.asarray(density, "<f4").reshape(10, 10)),
            "box": arr(np.array(box, "<f8")), "features": arr(np.zeros((3, 80, 80), "<f4")),
            "n_valid": 10, "tx_pose": arr(np.array([-20.0, 0.0, 1.8, 0.0])),
            "rx_pose": arr(np.array([20.0, 0.0, 1.8, 0.0])), "tx_velocity": arr(np.zeros(3)),
            "rx_velocity": arr(np.zeros(3)), "scatterers": arr(np.zeros((0, 3), "<f4")),
            "scatterer_class": arr(np.zeros(0, "|u1")), "scatterer_cluster": arr(np.zeros(0, "<i4")),
            "sources": src, "timings_ms": {}}


class Injector:
    def __init__(self, master_uri, seed=0):
        self.rng = np.random.default_rng(seed)
        self.ctx = zmq.Context()
        self.pub = self.ctx.socket(zmq.XPUB)
        self.pub.setsockopt(zmq.LINGER, 0)
        self.pub.setsockopt(zmq.SNDHWM, 100_000)
        self.pub.bind("tcp://127.0.0.1:0")
        self.endpoint = self.pub.getsockopt_string(zmq.LAST_ENDPOINT)
        self.master = self.ctx.socket(zmq.DEALER)
        self.master.setsockopt(zmq.LINGER, 0)
        self.master.connect(master_uri)
        self.sub = self.ctx.socket(zmq.SUB)
        self.sub.setsockopt(zmq.SUBSCRIBE, b"/Car1/lidar")
        self.sub_eps = set()
        self.topics = {f"/{v}/lidar": "LidarScan" for v in VEHICLES}
        self.topics.update({f"/links/{l}/density": "ScattererMap" for l in links()})
        self.subscribed = set()
        self.present = None
        self.id = f"fault_injector-{os.getpid()}"
        self.counts: dict[str, int] = {}
        self.next_hb = 0.0
        self.walk = 0   # the stamp of the walking link's last map (density_walk)

    def heartbeat(self):
        req = {"op": "heartbeat", "id": self.id, "node": "fault_injector", "pid": os.getpid(),
               "host": socket.gethostname(), "endpoint": self.endpoint,
               "pubs": {t: {"type": ty, "sent": 0, "oversize": 0, "unheard": 0, "subscribers": 0}
                        for t, ty in self.topics.items()},
               "subs": {"/Car1/lidar": {"type": "LidarScan", "received": 0, "dropped": 0, "malformed": 0,
                                        "latest": True, "publishers": len(self.sub_eps)}}}
        self.master.send_multipart([b"", msgpack.packb(req, use_bin_type=True)])
        self.next_hb = time.monotonic() + 0.5

    def service(self):
        if time.monotonic() >= self.next_hb:
            self.heartbeat()
        while self.master.poll(0):
            rep = msgpack.unpackb(self.master.recv_multipart()[-1], raw=False)
            for p in (rep.get("publishers") or {}).get("/Car1/lidar", []):
                ep = p.get("endpoint")
                if ep and ep not in self.sub_eps and ep != self.endpoint:
                    self.sub.connect(ep)
                    self.sub_eps.add(ep)
        while self.pub.poll(0):
            ev = self.pub.recv()
            if ev and ev[0] == 1:
                self.subscribed.add(ev[1:].decode(errors="replace"))
        while self.sub.poll(0):
            t, payload = self.sub.recv_multipart()[:2]
            if t == b"/Car1/lidar":
                try:
                    self.present = msgpack.unpackb(payload, raw=False)["header"]["stamp_ns"]
                except Exception:
                    pass

    def wait_ready(self, timeout_s=60.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.service()
            lidar = all(t in self.subscribed for t in self.topics if t.endswith("/lidar"))
            dens = all(t in self.subscribed for t in self.topics if t.endswith("/density"))
            if lidar and dens and self.present is not None:
                return True
            time.sleep(0.02)
        return False

    def send(self, topic, frames, kind):
        self.pub.send_multipart([topic.encode(), *frames])
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def one(self, seq):
        r = self.rng
        v = VEHICLES[int(r.integers(len(VEHICLES)))]
        link = links()[int(r.integers(18))]
        now = self.present or 0
        pts = r.normal(0, 10, (int(r.integers(0, 300)), 3))
        choice = int(r.integers(24))
        lt, dt = f"/{v}/lidar", f"/links/{link}/density"
        good = msgpack.packb(lidar_scan(v, now, seq, pts), use_bin_type=True)
        if choice == 0:
            self.send(lt, [bytes(r.integers(0, 256, int(r.integers(1, 400)), dtype=np.uint8))], "random_bytes")
        elif choice == 1:
            self.send(lt, [good[: int(r.integers(1, len(good)))]], "truncated")
        elif choice == 2:
            b = bytearray(good)
            for i in r.integers(0, len(b), 4):
                b[i] ^= 1 << int(r.integers(8))
            self.send(lt, [bytes(b)], "bit_flips")
        elif choice == 3:
            m = lidar_scan(v, now, seq, pts)
            m["_v"] = 2
            self.send(lt, [msgpack.packb(m, use_bin_type=True)], "wrong_version")
        elif choice == 4:
            self.send(dt, [good], "wrong_type")
        elif choice == 5:
            self.send(lt, [good, b"extra"], "three_frames")
        elif choice == 6:
            m = lidar_scan(v, now, seq, pts)
            m["points"]["shape"] = [10**9, 3]
            self.send(lt, [msgpack.packb(m, use_bin_type=True)], "bad_shape")
        elif choice == 7:
            m = lidar_scan(v, now, seq, pts)
            del m["pose"]
            self.send(lt, [msgpack.packb(m, use_bin_type=True)], "missing_field")
        elif choice in (8, 9):
            self.send(lt, [msgpack.packb(lidar_scan(v, now + int(r.choice([2, 60, 10**6])) * S, seq, pts),
                                         use_bin_type=True)], "future_stamp")
        elif choice in (10, 11):
            self.send(lt, [msgpack.packb(lidar_scan(v, max(0, now - int(r.choice([2, 30, 10**4])) * S), seq, pts),
                                         use_bin_type=True)], "past_stamp")
        elif choice == 12:
            p = pts.copy() if len(pts) else np.zeros((5, 3))
            p[int(r.integers(len(p)))] = np.nan
            self.send(lt, [msgpack.packb(lidar_scan(v, now, seq, p), use_bin_type=True)], "nan_points")
        elif choice == 13:
            p = pts.copy() if len(pts) else np.zeros((5, 3))
            p[0, 0] = np.inf if r.random() < 0.5 else 1e30
            self.send(lt, [msgpack.packb(lidar_scan(v, now, seq, p), use_bin_type=True)], "inf_or_huge_points")
        elif choice == 14:
            pose = [np.nan, 0.0, 1.8, 0.0] if r.random() < 0.5 else [1e30, 1e30, 1.8, 0.0]
            self.send(lt, [msgpack.packb(lidar_scan(v, now, seq, pts, pose=pose), use_bin_type=True)],
                      "nan_or_huge_pose")
        elif choice == 15:
            self.send(lt, [msgpack.packb(lidar_scan(v, now, seq, np.zeros((0, 3))), use_bin_type=True)],
                      "empty_cloud")
        elif choice == 16:
            self.send(lt, [msgpack.packb(lidar_scan(v, now, seq, pts[:3]), use_bin_type=True)], "sparse_cloud")
        elif choice == 17:
            self.send(lt, [msgpack.packb(lidar_scan(v, now, seq, np.ones((500, 3))), use_bin_type=True)],
                      "degenerate_cloud")
        elif choice == 18:
            other = VEHICLES[(VEHICLES.index(v) + 1) % 6]
            self.send(lt, [msgpack.packb(lidar_scan(other, now, seq, pts), use_bin_type=True)], "wrong_vehicle")
        elif choice == 19:
            self.send(lt, [msgpack.packb(lidar_scan(v, now, seq, pts, velocity=[np.inf, 0, 0]), use_bin_type=True)],
                      "inf_velocity")
        elif choice == 20:
            d = r.random((10, 10))
            d[3, 3] = np.nan if r.random() < 0.5 else -1.0
            self.send(dt, [msgpack.packb(density_map(link, now, seq, d), use_bin_type=True)], "bad_density")
        elif choice == 22:
            # plausible values, too many scatterers for the channel model: 9,999 / m^2, or 1 / m^2 over a 20 km box
            if r.random() < 0.5:
                m = density_map(link, now, seq, np.full((10, 10), 9999.0))
            else:
                m = density_map(link, now, seq, np.ones((10, 10)), box=(-9999.0, -9999.0, 9999.0, 9999.0))
            self.send(dt, [msgpack.packb(m, use_bin_type=True)], "too_many_scatterers")
        elif choice == 23:
            # one link's maps, each stamped 0.9 s after the one before: within max_ahead_s of the newest stamp
            self.walk = max(self.walk, now) + 9 * S // 10
            self.send("/links/Car1-Car2/density",
                      [msgpack.packb(density_map("Car1-Car2", self.walk, seq, np.zeros((10, 10))), use_bin_type=True)],
                      "density_walk")
        else:
            stamp = now + 10**5 * S if r.random() < 0.5 else max(0, now - 10**4 * S)
            self.send(dt, [msgpack.packb(density_map(link, stamp, seq, r.random((10, 10)) * 1e-3),
                                         use_bin_type=True)], "density_bad_stamp")

    def run(self, frames, rate):
        t0 = time.monotonic()
        for seq in range(frames):
            self.one(seq)
            if seq % 50 == 0:
                self.service()
            due = t0 + (seq + 1) / rate
            while time.monotonic() < due:
                time.sleep(max(0.0, min(0.01, due - time.monotonic())))
        self.service()
        return time.monotonic() - t0

    def close(self):
        try:
            self.master.send_multipart([b"", msgpack.packb({"op": "bye", "id": self.id})])
        except zmq.ZMQError:
            pass
        time.sleep(0.1)
        self.ctx.destroy(0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--master", default=os.environ.get("SOMV2V_MASTER_URI", "tcp://127.0.0.1:11511"))
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--rate", type=float, default=800.0, help="frames per second")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ready-timeout", type=float, default=60.0)
    a = ap.parse_args(argv)
    inj = Injector(a.master, a.seed)
    try:
        if not inj.wait_ready(a.ready_timeout):
            print(json.dumps({"error": "the pipeline did not subscribe", "subscribed": sorted(inj.subscribed)}))
            return 1
        t_start = time.time()
        dur = inj.run(a.frames, a.rate)
        print(json.dumps({"sent": sum(inj.counts.values()), "seconds": round(dur, 2), "start_unix": t_start,
                          "end_unix": time.time(), "kinds": dict(sorted(inj.counts.items()))}), flush=True)
        return 0
    finally:
        inj.close()


if __name__ == "__main__":
    sys.exit(main())
