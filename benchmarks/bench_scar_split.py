"""The scar node's frame, with inference split across the feature threads or batched after them (issue 13)

    .venv/bin/python benchmarks/bench_scar_split.py [--bag bags/bench_crossroad.mcap] [--frames 30] [--repeats 3]

``FramePipeline.run`` on real frames of a LiDAR bag (18 links, 9 unordered pairs, the shipped model),
paced as the node is: 100 ms of sleep before each frame (a loop called back to back hides the cost of
waking threads that the node pays every frame; ``--gap-ms 0`` shows it, ``--gap spin-both`` keeps
both cores busy through the gap instead). Modes, interleaved frame by frame so that background
load hits them alike:
- ``batched, infer 2 threads``: features in 2 threads, then one batched call, ONNX Runtime 2 threads
  (the node before infer_split);
- ``batched, infer 1 thread``: the same with a 1-thread session;
- ``split, infer 1 thread``: each of the 2 feature threads takes every other pair through features and
  then their inference (``infer_split``, the node's default);
- ``split, threads pinned``: the same with feature thread k pinned to CPU k (``pin_threads``);
- ``split, pinned, balanced``: the same with the pairs taken from one queue, longest first by their
  time in the previous frame (``FramePipeline._balanced``, the node's default since the eighteenth session).
Printed per mode: wall time of the frame, median / p90 / p99 / max (ms), and the process CPU time per
frame (ms). The densities of the modes are checked equal frame by frame.
"""
import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def spin(ms):
    end = time.perf_counter() + ms / 1e3
    while time.perf_counter() < end:
        pass


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", default="bags/bench_crossroad.mcap")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gap-ms", type=float, default=100.0)
    ap.add_argument("--gap", choices=("sleep", "spin", "spin-both"), default="sleep",
                    help="the gap before each frame: sleep (the machine idles, as the node waits), a busy loop "
                         "in the main thread, or busy loops on both cores (in each mode's two pool threads)")
    ap.add_argument("--model", default=None)
    args = ap.parse_args()
    from bench_scar_frame import frames_of, node_kernels
    from nodes.scar import FramePipeline, select_links, warm_up
    from nodes.scar_model import load_model
    from runtime.bench import BENCH_BAG, ensure_bag
    from somv2v.world.scenario import load_scenario
    node_kernels()
    frames = frames_of(ensure_bag(args.bag, 5.0, simulate_over=args.bag == BENCH_BAG), args.frames)
    links = select_links(load_scenario(None), "all")
    vehicles = sorted({v for _, a, b in links for v in (a, b)})
    modes = {"batched, infer 2 threads": FramePipeline(links, load_model(args.model, 2), threads=2),
             "batched, infer 1 thread": FramePipeline(links, load_model(args.model, 1), threads=2),
             "split, infer 1 thread": FramePipeline(links, load_model(args.model, 1), threads=2, split_infer=True,
                                                    balance=False),
             "split, threads pinned": FramePipeline(links, load_model(args.model, 1), threads=2, split_infer=True,
                                                    pin_threads=True, balance=False),
             "split, pinned, balanced": FramePipeline(links, load_model(args.model, 1), threads=2,
                                                      split_infer=True, pin_threads=True)}
    for p in modes.values():
        warm_up(p, vehicles)
    wall = {k: [] for k in modes}
    cpu = {k: 0.0 for k in modes}
    differ = 0
    for _ in range(args.repeats):
        for scans in frames:
            ref = None
            for k, p in modes.items():
                if args.gap == "sleep":
                    time.sleep(args.gap_ms / 1e3)
                elif args.gap == "spin":
                    spin(args.gap_ms)
                else:
                    list(p.pool.map(spin, (args.gap_ms, args.gap_ms)))
                c0, t0 = time.process_time(), time.perf_counter()
                out = p.run(scans, 0)
                wall[k].append((time.perf_counter() - t0) * 1e3)
                cpu[k] += time.process_time() - c0
                d = np.stack([m.density for m in out])
                if ref is None:
                    ref = d
                differ += not np.array_equal(d, ref)
    n = args.repeats * len(frames)
    print(f"{len(frames)} frames x {args.repeats}, {len(links)} links, {args.gap_ms:.0f} ms gap ({args.gap}) before each frame; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; frames whose densities differ "
          f"between modes: {differ}")
    print(f"  {'mode':<28} {'p50':>7} {'p90':>7} {'p99':>7} {'max':>7}  (ms wall)   CPU ms/frame")
    for k, v in wall.items():
        q = np.percentile(v, [50, 90, 99])
        print(f"  {k:<28} {q[0]:7.1f} {q[1]:7.1f} {q[2]:7.1f} {max(v):7.1f}   {cpu[k] * 1e3 / n:10.1f}")


if __name__ == "__main__":
    main()
