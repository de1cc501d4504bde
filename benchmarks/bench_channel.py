"""Benchmark: time to produce one link's channel state (scatterers -> CIR + summary) and 18 links'.

    .venv/bin/python benchmarks/bench_channel.py [--data data --vtd high] [--runs 50]

Inputs are the dataset's first snapshots (real density maps, boxes and LiDAR features of 18 links)
when a dataset is present, otherwise synthetic maps of similar occupancy. Each run advances every
link by one 100 ms frame (the stateful, time-consistent path of the live node). Prints the median
and the 90th percentile over the runs.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from somv2v.channel.api import LinkChannel
from somv2v.channel.params import ChannelParams


def synthetic_links(n=18, seed=0):
    rng = np.random.default_rng(seed)
    links = []
    for _ in range(n):
        dens = np.zeros((10, 10))
        f = np.zeros((3, 80, 80), np.float32)
        box = np.array([-75.0, -37.0, 75.0, 37.0])
        area = 15.0 * 7.4
        for c in rng.permutation(100)[:14]:
            i, j = divmod(int(c), 10)
            dens[i, j] = rng.integers(1, 5) / area
            f[0, 8 * i:8 * i + 8, 8 * j:8 * j + 8] = rng.random((8, 8)) > 0.6
            f[1, 8 * i:8 * i + 8, 8 * j:8 * j + 8] = 8.0 if rng.random() < 0.7 else 1.3
        links.append(dict(density=dens, box=box, feature_maps=f, tx_pos=np.array([-40.0, -2, 1.75]),
                          rx_pos=np.array([40.0, 2, 1.75]), tx_vel=np.array([1.0, 0, 0]), rx_vel=np.array([-0.8, 0, 0])))
    return links


def dataset_links(root, vtd, n_frames):
    from somv2v.channel.rtdata import RTDataset
    ds = RTDataset(root, vtd)
    frames = []
    for s in ds.snapshots[:n_frames]:
        frames.append([ds.link(s, li) for li in range(len(ds.links))])
    return frames, ds


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data")
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--runs", type=int, default=50)
    args = ap.parse_args(argv)
    try:
        params = ChannelParams.load(args.vtd)
    except Exception:  # noqa: BLE001
        params = ChannelParams()
    src = "synthetic"
    frames = None
    if (Path(args.data) / args.vtd / "manifest.json").exists():
        try:
            fr, ds = dataset_links(args.data, args.vtd, min(args.runs + 5, 60))
            frames = [[dict(density=l.density, box=l.box, feature_maps=l.features, tx_pos=l.tx_pos, rx_pos=l.rx_pos,
                            tx_vel=l.tx_vel, rx_vel=l.rx_vel) for l in f] for f in fr]
            src = f"{args.data}/{args.vtd} (first {len(frames)} snapshots, {len(frames[0])} links)"
        except Exception as exc:  # noqa: BLE001
            print(f"dataset not usable ({exc}); synthetic inputs")
    if frames is None:
        base = synthetic_links()
        frames = [base] * 60
    n_links = len(frames[0])
    chans = [LinkChannel(params, seed=i) for i in range(n_links)]
    # warm-up: a few frames (numpy/scipy first calls, state build-up)
    for k in range(3):
        for ch, inp in zip(chans, frames[k % len(frames)]):
            ch.update(0.1 * k, **inp)
    one, all_, cpu_one, cpu_all = [], [], [], []
    n_paths = []
    for r in range(args.runs):
        k = 3 + r
        fr = frames[k % len(frames)]
        t = 0.1 * k
        c0, t0 = time.process_time(), time.perf_counter()
        res = chans[0].update(t, **fr[0])
        c1, t1 = time.process_time(), time.perf_counter()
        for ch, inp in zip(chans[1:], fr[1:]):
            res2 = ch.update(t, **inp)
            n_paths.append(res2.n_paths)
        c2, t2 = time.process_time(), time.perf_counter()
        one.append((t1 - t0) * 1e3)
        all_.append((t2 - t0) * 1e3)
        cpu_one.append((c1 - c0) * 1e3)
        cpu_all.append((c2 - c0) * 1e3)
        n_paths.append(res.n_paths)
    q = lambda xs, p: float(np.percentile(xs, p))  # noqa: E731
    print(f"inputs: {src}; params: {'fitted ' + args.vtd if params.fitted else 'defaults'}; runs: {args.runs}")
    print(f"paths per link: median {statistics.median(n_paths):.0f}, max {max(n_paths)}")
    try:
        load = " ".join(f"{x:.1f}" for x in __import__("os").getloadavg())
    except OSError:
        load = "n/a"
    print(f"load average: {load} (wall times include waiting for a core on a shared machine; CPU = process time)")
    print(f"1 link : wall median {statistics.median(one):.3f} ms (p90 {q(one, 90):.3f})   CPU median {statistics.median(cpu_one):.3f} ms")
    print(f"{n_links} links: wall median {statistics.median(all_):.3f} ms (p90 {q(all_, 90):.3f})   CPU median "
          f"{statistics.median(cpu_all):.3f} ms   min {min(all_):.3f} ms   goal: well under 20 ms")


if __name__ == "__main__":
    main()
