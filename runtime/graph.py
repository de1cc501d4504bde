"""Run the pipeline as separate processes from Python: used by the replay test and `somv2v bench`.

GraphRun writes a launch file for scar + channel nodes, starts `somv2v launch` on a private
master port, waits until every topic of the graph is connected end to end (ZeroMQ drops
what is published before a subscriber has joined), then replays a bag into it.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from somv2v.errors import SomError

from . import master
from .client import Subscriber, channel_topics
from .introspect import latency_ms, topics_table


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def node_cpu_seconds(uri: str) -> dict:
    """CPU time (user + system, s) used so far by each node registered at the master ``uri``, from /proc."""
    rep = master.request({"op": "list"}, uri, 500)
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for n in (rep or {}).get("nodes", []):
        try:
            fields = Path(f"/proc/{n['pid']}/stat").read_text().rsplit(")", 1)[1].split()
            out[n["node"]] = (int(fields[11]) + int(fields[12])) / tick
        except (OSError, KeyError, IndexError, ValueError):
            pass
    return out


class GraphError(SomError):
    pass


def stop_process(proc: subprocess.Popen, timeout_s: float = 10) -> None:
    """SIGTERM (a launch then stops its nodes cleanly), SIGKILL if it is not gone in ``timeout_s``."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()


@dataclass
class Received:
    link: str
    stamp_ns: int
    latency_ms: float        # receive time - earliest source scan publication
    delivery_ms: float       # receive time - ChannelState publication
    timings_ms: dict
    state: object = None     # the ChannelState itself, with collect(keep=True)
    seq: int = -1            # its header.seq: the channel worker's count of that link's states


class GraphRun:
    def __init__(self, links, model=None, channel_procs=2, scar_params=None, log_path=None, extra_nodes=(),
                 scar_workers=1, scenario=None, channel_params=None):
        self.links = list(links)
        self.uri = f"tcp://127.0.0.1:{free_port()}"
        self.env = dict(os.environ, SOMV2V_MASTER_URI=self.uri, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        # the launch file's own sharding (runtime/sharding.py): the links once, `workers: N` per node
        common = {"scenario": str(scenario)} if scenario else {}
        nodes = [{"node": "scar", "params": {"model": model, "workers": int(scar_workers), **common,
                                             **(scar_params or {})}},
                 {"node": "channel", "params": {"workers": max(1, min(channel_procs, len(self.links))), **common,
                                                **(channel_params or {})}}]
        nodes += list(extra_nodes)   # launch-file entries started beside the graph (e.g. the foxglove view)
        doc = {"master": "auto", "links": self.links, "nodes": nodes}
        from .sharding import PAIR_SHARDED, shard
        self.scar_shards = shard(self.links, int(scar_workers), "scar" in PAIR_SHARDED)
        self.tmp = tempfile.TemporaryDirectory(prefix="somv2v_graph_")
        self.launch_file = Path(self.tmp.name) / "graph.yaml"
        self.launch_file.write_text(yaml.safe_dump(doc))
        self.log_path = Path(log_path) if log_path else Path(self.tmp.name) / "launch.log"
        self.proc = None
        self.sub = None

    def __enter__(self):
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", str(self.launch_file)],
                                     env=self.env, stdout=self._log, stderr=subprocess.STDOUT)
        return self

    def log_text(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def graph_topics(self):
        vehicles = sorted({v for l in self.links for v in l.split("-", 1)})
        return ([f"/{v}/lidar" for v in vehicles] + [f"/links/{l}/density" for l in self.links]
                + channel_topics(self.links))

    def wait_ready(self, timeout_s=60.0) -> None:
        """Every density and channel topic has a publisher that sees a subscriber, and our client is connected."""
        self.sub = Subscriber(channel_topics(self.links), "ChannelState", master_uri=self.uri)
        need = [t for t in self.graph_topics() if not t.endswith("/lidar")]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise GraphError(f"launch exited with {self.proc.returncode}:\n{self.log_text()[-3000:]}")
            if "exited with code" in self.log_text():
                raise GraphError(f"a node of the graph exited:\n{self.log_text()[-3000:]}")
            self.sub.recv(0.1)
            rep = master.request({"op": "list"}, self.uri, 300)
            if rep and self.sub.connected():
                nodes = rep["nodes"]
                subscribed = {t: 0 for t in need}
                for n in nodes:
                    for t, p in (n.get("pubs") or {}).items():
                        if t in subscribed:
                            subscribed[t] += p.get("subscribers", 0)
                if all(subscribed.values()):
                    return
        raise GraphError(f"graph not connected after {timeout_s} s:\n{self.log_text()[-3000:]}")

    def replay(self, bag, rate=1.0, start=0.0, duration=0.0) -> subprocess.Popen:
        vehicles = sorted({v for l in self.links for v in l.split("-", 1)})
        topics = "[" + ",".join(f"/{v}/lidar" for v in vehicles) + "]"
        # every scar worker that needs a vehicle must be connected before the first frame, or its links
        # miss it (a sharded graph would then differ from the unsharded one by load, not by sharding)
        need = {v: sum(1 for part in self.scar_shards if any(v in l.split("-", 1) for l in part)) for v in vehicles}
        counts = "{" + ", ".join(f"/{v}/lidar: {max(1, n)}" for v, n in need.items()) + "}"
        return subprocess.Popen([sys.executable, "-m", "runtime.runner", "replay", f"bag:={bag}", f"rate:={rate}",
                                 f"start:={start}", f"duration:={duration}", f"topics:={topics}", f"wait_subscribers:={counts}",
                                 "__name:=replay"], env=dict(self.env, SOMV2V_LAUNCHED="1"),
                                stdout=self._log, stderr=subprocess.STDOUT)

    def collect(self, replay: subprocess.Popen, idle_s=2.0, timeout_s=120.0, keep=False) -> list[Received]:
        """ChannelStates until the replay has ended and nothing arrived for idle_s (keep: with the messages)."""
        out, last, end = [], time.monotonic(), time.monotonic() + timeout_s
        while time.monotonic() < end:
            r = self.sub.recv(0.1)
            if r is not None:
                topic, m, recv_ns = r
                out.append(Received(m.link, m.header.stamp_ns, latency_ms(m, recv_ns),
                                    (recv_ns - m.header.pub_time_ns) / 1e6, m.timings_ms, m if keep else None,
                                    m.header.seq))
                last = time.monotonic()
            elif replay.poll() is not None and time.monotonic() - last > idle_s:
                break
        return out

    def cpu_seconds(self) -> dict:
        """CPU time (user + system, s) used so far by each node of the graph, from /proc."""
        return node_cpu_seconds(self.uri)

    def topic_stats(self) -> dict:
        rep = master.request({"op": "list"}, self.uri, 500)
        return topics_table(rep["nodes"]) if rep else {}

    def __exit__(self, *exc):
        if self.sub is not None:
            self.sub.close()
        if self.proc:
            stop_process(self.proc, 5)
        self._log.close()
        self.tmp.cleanup()
