"""Two hosts in network namespaces, CURVE on: the driver of tests/test_two_hosts.py.

Run as `unshare -rn python tests/netns_two_hosts.py` (a user namespace: no real root needed).
This process's network namespace is host A (10.15.0.1); it makes host B (10.15.0.2) with
`unshare -n`, joined by a veth pair. A runs the master and a LiDAR source, B runs a relay
(lidar -> a ChannelState per scan), A runs a prefix subscriber (`/links/`). Then two
intruders on B try to listen: one without CURVE, one with a key the directory does not
allow. Prints one JSON line of what each saw.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
A, B, PORT = "10.15.0.1", "10.15.0.2", 11511

RELAY = r"""
import msgs
from msgs import examples
from runtime import transport
n = transport.Node("relay")
out = n.advertise("/links/Car1-Car2/channel", "ChannelState")
def on_scan(topic, scan, recv_ns):
    m = examples.channel_state("Car1-Car2")
    m.header.seq = scan.header.seq
    m.header.stamp_ns = scan.header.stamp_ns
    src = msgs.Source("Car1", scan.header.stamp_ns, scan.header.seq, scan.header.pub_time_ns)
    m.sources = [src, src]
    out.publish(m)
n.subscribe("/Car1/lidar", "LidarScan", on_scan, latest=True)
n.spin()
"""

INTRUDER = r"""
import json, sys, time, zmq
from runtime import curve, transport
endpoint, server_key, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
keys = curve.load() if curve.key_dir() else None
n = transport.Node("intruder")
n.subscribe("/Car1/lidar", "LidarScan")
ctx = zmq.Context()
raw = ctx.socket(zmq.SUB)
if keys is not None:
    curve.client(raw, keys, server_key)
raw.setsockopt(zmq.SUBSCRIBE, b"")
raw.connect(endpoint)
got_node = got_raw = 0
end = time.monotonic() + seconds
while time.monotonic() < end:
    got_node += len(n.poll(0.05))
    while raw.poll(0):
        raw.recv_multipart()
        got_raw += 1
print(json.dumps({"node_messages": got_node, "raw_messages": got_raw, "master_answered": n.master_seen}), flush=True)
n.close()
ctx.destroy(0)
"""


def sh(*cmd):
    subprocess.run(cmd, check=True, capture_output=True, text=True)


def main() -> int:
    sh("ip", "link", "set", "lo", "up")
    host_b = subprocess.Popen(["unshare", "-n", "sleep", "600"])
    procs = [host_b]
    try:
        time.sleep(0.2)
        sh("ip", "link", "add", "va", "type", "veth", "peer", "name", "vb", "netns", f"/proc/{host_b.pid}/ns/net")
        sh("ip", "addr", "add", f"{A}/24", "dev", "va")
        sh("ip", "link", "set", "va", "up")
        on_b = ["nsenter", "-t", str(host_b.pid), "-n", "--"]
        sh(*on_b, "ip", "link", "set", "lo", "up")
        sh(*on_b, "ip", "addr", "add", f"{B}/24", "dev", "vb")
        sh(*on_b, "ip", "link", "set", "vb", "up")

        sys.path.insert(0, str(ROOT))
        from runtime import curve
        tmp = Path(tempfile.mkdtemp(prefix="somv2v_keys_"))
        curve.generate(tmp / "bus", ["hostA", "hostB"])
        curve.generate(tmp / "other", ["intruder"])  # a valid certificate the bus does not list
        base = dict(os.environ, PYTHONPATH=str(ROOT), SOMV2V_MASTER_URI=f"tcp://{A}:{PORT}", SOMV2V_LOG_LEVEL="WARNING")
        env_a = dict(base, SOMV2V_CURVE_KEYS=str(tmp / "bus"), SOMV2V_CURVE_NAME="hostA", SOMV2V_BIND_HOST=A)
        env_b = dict(base, SOMV2V_CURVE_KEYS=str(tmp / "bus"), SOMV2V_CURVE_NAME="hostB", SOMV2V_BIND_HOST=B)
        py = [sys.executable, "-u"]
        procs.append(subprocess.Popen(py + ["-m", "runtime.runner", "master", f"uri:=tcp://{A}:{PORT}"], env=env_a))
        procs.append(subprocess.Popen(py + ["-m", "runtime.runner", "synthetic_lidar", "vehicles:=[Car1]",
                                            "rate_hz:=10", "n_points:=1000"], env=env_a))
        procs.append(subprocess.Popen(on_b + py + ["-c", RELAY], env=env_b))

        os.environ.update(env_a)
        from runtime import master, transport
        sub = transport.Node("prefix_sub")
        sub.subscribe("/links/", None, prefix=True)

        def listen(seconds):
            got, lat = 0, []
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                for topic, msg, recv_ns in sub.poll(0.05):
                    got += 1
                    lat.append((recv_ns - min(s.pub_time_ns for s in msg.sources)) / 1e6)
            return got, sorted(lat)

        end = time.monotonic() + 60
        while listen(0.5)[0] == 0:  # the graph is up when the first relayed message crosses back
            if time.monotonic() > end:
                raise SystemExit("no message crossed the two hosts in 60 s")
        before, lat = listen(3.0)
        nodes = master.request({"op": "list"})["nodes"]
        lidar = next(n for n in nodes if "/Car1/lidar" in (n.get("pubs") or {}))
        args = [lidar["endpoint"], lidar["key"], "3"]
        keyless = {k: v for k, v in env_b.items() if not k.startswith("SOMV2V_CURVE")}
        wrong = dict(env_b, SOMV2V_CURVE_KEYS=str(tmp / "other"), SOMV2V_CURVE_NAME="intruder")
        intruders = [subprocess.Popen(on_b + py + ["-c", INTRUDER, *args], env=e, stdout=subprocess.PIPE, text=True)
                     for e in (keyless, wrong)]
        during, _ = listen(3.5)
        reports = [json.loads(p.communicate(timeout=30)[0].strip().splitlines()[-1]) for p in intruders]
        names = sorted(n["node"] for n in master.request({"op": "list"})["nodes"])
        sub.close()
        print(json.dumps({"prefix_before": before, "prefix_during": during,
                          "latency_p50_ms": lat[len(lat) // 2] if lat else None,
                          "keyless": reports[0], "wrong_key": reports[1], "nodes": names,
                          "lidar_endpoint": lidar["endpoint"]}), flush=True)
        return 0
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":
    sys.exit(main())
