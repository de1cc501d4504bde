"""The scar + channel stages in-process, frame by frame, deterministic: a bag of scans -> a bag with
every topic the live graph publishes (/links/<l>/density, /scatterers, /channel) beside the scans.

For exports, figures and tests where the timing of separate processes does not matter. It uses the
nodes' own classes (nodes.scar.FramePipeline, nodes.channel.ChannelBank) and content checks, so the results
are the live graph's when no frame is dropped.
"""
from __future__ import annotations

import logging

import msgs

from .bag import BagWriter, read_bag

log = logging.getLogger("offline")


def process_scans(scans, links, model=None, vtd="high", counters: dict | None = None, align="streets"):
    """scans: LidarScan messages -> yields (topic, message) for the scans and every link result, frame by frame.

    The nodes' content checks apply, as live: a scan scar would reject, a map channel would reject, a link the
    model fails on and a state that is not finite are counted in ``counters`` (``rejected``, ``withheld``) and
    skipped, the rest goes on. A scan with a NaN velocity stopped the whole run, and one at 200 m/s (over the
    live limit of 150) was modelled, with Dopplers of 18.8 kHz (a channel review, 31st session). The stamp rules
    (StampGuard) do not apply: offline there is no clock to judge them by."""
    from nodes.channel import ChannelBank, map_problem, state_problem
    from nodes.scar import FramePipeline, pair_frames
    from nodes.scar_model import load_model
    from somv2v.channel.api import ChannelParams
    from somv2v.input_guard import check_scan
    counters = {} if counters is None else counters
    for k in ("rejected", "withheld"):
        counters.setdefault(k, 0)
    # align: scar's grid (the streets' frame by default; "off" or a fixed yaw in degrees, as the node's parameter)
    pipe = FramePipeline([(l, *l.split("-", 1)) for l in links], load_model(model, 1), threads=1, align=align)
    bank = ChannelBank(ChannelParams.load(vtd))

    def refuse(what, why):
        counters["rejected"] += 1
        if counters["rejected"] <= 3:
            log.warning("rejected %s: %s", what, why)
    ok = []
    for s in scans:
        bad = check_scan(s.points, s.pose, s.velocity)
        if bad:
            refuse(f"the scan of {s.vehicle} at {s.header.stamp_ns / 1e9:.3f} s", bad)
            continue
        ok.append(s)
    frames = pair_frames(ok)   # scar's pairing: the scans of a frame within sync_tolerance_ms
    for stamp in sorted(frames):
        for v, s in sorted(frames[stamp].items()):
            yield f"/{v}/lidar", s
        maps = []
        out = pipe.run(frames[stamp], stamp)
        pipe.finish_frame()   # as the node, after the frame's maps (the street frames' re-estimates)
        for m in out:
            bad = map_problem(m)
            if bad:
                refuse(f"the map of {m.link} at {stamp / 1e9:.3f} s", bad)
                continue
            maps.append(m)
        for m, r in zip(maps, bank.update_many(maps)):   # the frame's links in one batch, as the node
            if isinstance(r, Exception):   # a ChannelInputError: that link was reset, the others go on
                refuse(f"the map of {m.link} at {stamp / 1e9:.3f} s", r)
                continue
            state, scat = r
            bad = state_problem(state)
            if bad:
                counters["withheld"] += 1
                refuse(f"the state of {m.link} at {stamp / 1e9:.3f} s", f"output withheld: {bad}")
                continue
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
