"""foxglove node: the live pipeline in Foxglove (a WebSocket server of foxglove-sdk, the `view` extra).

Subscribes to /<vehicle>/lidar, /links/<link>/scatterers (or /density) and /links/<link>/channel,
and serves them in Foxglove's well-known schemas (somv2v/view/publisher.py lists the topics).
Open Foxglove, "Open connection", ws://127.0.0.1:8765, and import docs/foxglove/somv2v_layout.json.
Parameters: host (127.0.0.1: loopback unless configured), port (8765), links ("all" or a list),
scatterers (true: the channel node's sampled scatterers with class and cluster; false: the scar
node's density maps only), max_points (30000 per cloud; 0 = every point), scenario (null = shipped).
A message the view cannot build or should not show (non-finite pose, an empty grid, a vehicle or link name that
is not its topic's or not this view's, a stamp past Foxglove's time range) is counted (`rejected`) and
skipped. A link's scatterers are subscribed to on the bus only once a Foxglove client watches its scene (and then
kept).
"""
from __future__ import annotations

import logging
import time

from runtime.introspect import latency_ms
from runtime.params import check_known, get, params_checked
from runtime.transport import Node

log = logging.getLogger("foxglove")
KNOWN = {"host", "port", "links", "scatterers", "max_points", "scenario"}


def main(params, remaps, name, should_stop):
    from somv2v.io.errors import need
    from somv2v.world.scenario import load_scenario

    from .scar import node_topic_of, select_links
    check_known(params, KNOWN, name)
    foxglove = need("foxglove", "the foxglove node")
    from somv2v.view.publisher import ViewPublisher
    scenario = load_scenario(get(params, "scenario", None, str, name))
    links = [l[0] for l in select_links(scenario, get(params, "links", "all", (str, list), name))]
    vehicles = sorted({v for l in links for v in l.split("-", 1)})
    host, port = get(params, "host", "127.0.0.1", str, name), get(params, "port", 8765, int, name, lo=0, hi=65535)
    use_scat = get(params, "scatterers", True, bool, name)
    max_points = get(params, "max_points", 30000, int, name, lo=0)
    params_checked()
    ctx = foxglove.Context()
    view = ViewPublisher(ctx, links, max_points)
    view.advertise(vehicles)  # every channel exists before a client can connect (see ViewPublisher.advertise)
    try:
        server = foxglove.start_server(name="somv2v", host=host, port=port, context=ctx)
    except RuntimeError as exc:   # FoxgloveError: the port is taken, the host is not this machine's
        from somv2v.errors import SomError
        raise SomError(f"{name}: cannot serve on {host}:{port}: {str(exc).splitlines()[0]}") from None
    node = Node(name, remaps)
    for v in vehicles:
        node.subscribe(f"/{v}/lidar", "LidarScan", latest=True)
    for l in links:
        node.subscribe(f"/links/{l}/channel", "ChannelState", latest=True)
    # A link's scene needs its ScattererMaps (~80 kB each, with the ScaR features), which the channel node
    # encodes only while someone subscribes: subscribe on the bus once a Foxglove client watches that scene.
    scene_topic = {l: f"/links/{l}/{'scatterers' if use_scat else 'density'}" for l in links}
    watched = set()
    log.info("Foxglove WebSocket on ws://%s:%d: %d vehicles, %d links", host, server.port, len(vehicles), len(links))
    known = set(vehicles)

    def skip(topic, why) -> None:
        n = node.count("rejected")
        if n <= 3 or n % 100 == 0:
            log.warning("%s: skipped a message the view cannot show (#%d): %s", topic, n, why)
    next_check = 0.0
    try:
        while not should_stop():
            if time.monotonic() >= next_check:
                next_check = time.monotonic() + 0.5
                for l in view.watched_scenes(links):
                    if l not in watched:
                        watched.add(l)
                        node.subscribe(scene_topic[l], "ScattererMap", latest=True)
                        log.info("a client watches %s: subscribed to %s", l, scene_topic[l])
            items = node.poll(0.1)
            scans = False
            for topic, m, recv_ns in items:
                # checked against the name asked for: a remapped /Car1/lidar:=/sim/Car1/lidar arrives on the latter
                why = view.accept(node_topic_of(remaps, topic), m, known)
                if why:
                    skip(topic, why)
                    continue
                try:
                    kind = type(m).__name__
                    if kind == "LidarScan":
                        view.scan(m, recv_ns)
                        scans = True
                    elif kind == "ScattererMap":
                        view.scatterers(m, recv_ns)
                    else:
                        view.channel(m, latency_ms(m, recv_ns), recv_ns)
                except (ValueError, TypeError, ArithmeticError, IndexError) as exc:   # what accept did not foresee
                    skip(topic, f"{type(exc).__name__}: {exc}")
            if scans:
                view.frame_done(vehicles)
    finally:
        node.close()
        view.close()
        server.stop()
