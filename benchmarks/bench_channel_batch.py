"""Benchmark: the per-link channel model against the batched one (issue 13), in one process.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_channel_batch.py [--links 9 18 36] [--frames 20] [--repeats 5]

Inputs: real frames, the simulator's LiDAR of the nine link vehicles of crossroad_72 (high VTD) through
the shipped ScaR, so every link has its own recognised map; the first N of its 72 links are used.
For each N, each repeat runs both models from fresh channels over the same frames, alternating which
goes first, and times every frame after the first (the first has only births):

- model: ``LinkChannel.update`` per link vs ``ChannelBatch.update`` of all N links;
- bank: the node's ``ChannelBank.update`` per map vs ``update_many`` of the frame's maps (the
  messages built too).

Prints the medians over the repeats of the ms per link-update, their ratio, and the batched ms per
frame of the N links. The results of the two models are checked to be equal on the way.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def real_frames(n_frames: int, first: int = 300):
    from nodes.lidar_sim import Sim, to_msg
    from nodes.scar import FramePipeline, select_links
    from nodes.scar_model import load_model
    sim = Sim("crossroad_72", vtd="high")
    pipe = FramePipeline(select_links(sim.scenario, "all"), load_model(None, 1), threads=1)
    return [pipe.run({s.vehicle: to_msg(s, k) for s in sim.scans(first + k)}, (first + k) * 100_000_000)
            for k in range(n_frames)]


def args(m):
    return (m.header.stamp_ns / 1e9, m.density, m.box, m.features, m.tx_pose[:3], m.rx_pose[:3], m.tx_velocity,
            m.rx_velocity)


def time_model(frames, params, batched: bool):
    from somv2v.channel.api import LinkChannel, pair_seed
    from somv2v.channel.batch import ChannelBatch
    chans = [LinkChannel(params, seed=pair_seed(0, m.tx, m.rx)) for m in frames[0]]
    batch = ChannelBatch(chans)
    inputs = [[args(m) for m in maps] for maps in frames]
    per_frame, last = [], None
    for k, fr in enumerate(inputs):
        t0 = time.perf_counter()
        last = batch.update(fr) if batched else [ch.update(*a) for ch, a in zip(chans, fr)]
        if k:
            per_frame.append(time.perf_counter() - t0)
    return per_frame, last


def time_bank(frames, params, batched: bool):
    from nodes.channel import ChannelBank
    bank = ChannelBank(params)
    per_frame, last = [], None
    for k, maps in enumerate(frames):
        t0 = time.perf_counter()
        last = bank.update_many(maps) if batched else [bank.update(m) for m in maps]
        if k:
            per_frame.append(time.perf_counter() - t0)
    return per_frame, last


def same(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("delay_s", "gain", "doppler_hz", "kind")) \
        and a.summary == b.summary


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--links", type=int, nargs="+", default=[9, 18, 36])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    from somv2v.channel import map_kernels
    from somv2v.channel.api import ChannelParams
    kernels = map_kernels.warm_up()
    params = ChannelParams.load("high", None)
    t0 = time.perf_counter()
    frames = real_frames(a.frames)
    n_all = len(frames[0])
    from somv2v.channel.scatterers import counts_from_density
    scat = np.mean([counts_from_density(m.density.astype(np.float64), m.box).sum() for maps in frames for m in maps])
    print(f"# {a.frames} real frames of {n_all} links (crossroad_72, high VTD) in {time.perf_counter() - t0:.1f} s; "
          f"{scat:.1f} recognised scatterers per link on average; compiled map kernels: {kernels}")
    print(f"# median of {a.repeats} repeats, frames 2..{a.frames} timed, both variants alternating in one process")
    print(f"{'links':>5} {'what':>5} {'per-link ms/link':>17} {'batched ms/link':>16} {'ratio':>6} {'batched ms/frame':>17}")
    for n in a.links:
        sub = [maps[:n] for maps in frames]
        for what, fn in (("model", time_model), ("bank", time_bank)):
            res = {False: [], True: []}
            for r in range(a.repeats):
                outs = {}
                for batched in ((False, True) if r % 2 == 0 else (True, False)):
                    per_frame, outs[batched] = fn(sub, params, batched)
                    res[batched].append(sum(per_frame) / (len(per_frame) * n) * 1e3)
                if what == "model":
                    assert all(same(x, y) for x, y in zip(outs[False], outs[True])), "the batch differs"
                else:
                    assert all(same_state(x, y) for x, y in zip(outs[False], outs[True])), "the bank differs"
            one, many = statistics.median(res[False]), statistics.median(res[True])
            print(f"{n:>5} {what:>5} {one:>17.3f} {many:>16.3f} {one / many:>6.2f} {many * n:>17.2f}", flush=True)


def same_state(x, y) -> bool:
    (s1, _), (s2, _) = x, y
    return np.array_equal(s1.delay_s, s2.delay_s) and np.array_equal(s1.gain, s2.gain) and s1.summary == s2.summary


if __name__ == "__main__":
    main()
