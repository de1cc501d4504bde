"""The scar + channel stages in-process, frame by frame, deterministic: a bag of scans -> a bag with
every topic the live graph publishes (/links/<l>/density, /scatterers, /channel) beside the scans.

For exports, figures and tests where the timing of separate processes does not matter. It uses the
nodes' own classes (nodes.scar.FramePipeline, nodes.channel.ChannelBank), so the results are the
live graph's when no frame is dropped.
"""
from __future__ import annotations

import msgs

from .bag import BagWriter, read_bag


def process_scans(scans, links, model=None, vtd="high"):
    """scans: LidarScan messages -> yields (topic, message) for the scans and every link result, frame by frame."""
    from nodes.channel import ChannelBank
    from nodes.scar import FramePipeline
    from nodes.scar_model import load_model
    from somv2v.channel.api import ChannelParams
    pipe = FramePipeline([(l, *l.split("-", 1)) for l in links], load_model(model, 1), threads=1)
    bank = ChannelBank(ChannelParams.load(vtd))
    frames = {}
    for s in scans:
        frames.setdefault(s.header.stamp_ns, {})[s.vehicle] = s
    for stamp in sorted(frames):
        for v, s in sorted(frames[stamp].items()):
            yield f"/{v}/lidar", s
        maps = pipe.run(frames[stamp], stamp)
        for m, r in zip(maps, bank.update_many(maps)):   # the frame's links in one batch, as the node
            if isinstance(r, Exception):
                raise r
            state, scat = r
            yield f"/links/{m.link}/density", m
            yield f"/links/{m.link}/scatterers", scat
            yield f"/links/{m.link}/channel", state


def process_bag(bag, output, links, model=None, vtd="high") -> int:
    scans = [msgs.decode(m.payload) for m in read_bag(bag) if m.type == "LidarScan"]
    n = 0
    with BagWriter(output) as w:
        for topic, m in process_scans(scans, links, model, vtd):
            w.write_message(topic, m)
            n += 1
    return n
