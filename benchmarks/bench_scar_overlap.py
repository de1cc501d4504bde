"""How well do the scar node's two threads overlap, features and inference apart? (issue 13)

    .venv/bin/python benchmarks/bench_scar_overlap.py [--bag bags/bench_crossroad.mcap] [--frames 20] [--repeats 3]

On real frames of a LiDAR bag (the crossroad's 9 unordered pairs, the shipped model), medians of
frames x repeats, interleaved: each vehicle's prepared cloud; the features of the 9 pairs on one
thread and on a 2-thread pool (wall and process CPU time); inference of the 9 maps on a one-thread
session, and as two calls of 5 and 4 maps in parallel (what ``infer_split`` does). A pool whose
wall time is close to its single-thread time, while its CPU time is not higher, points at
serialisation (the GIL); a CPU time that grows with the threads points at the cores themselves.
Run ``py-spy record --gil`` on it to see what holds the GIL.
"""
import argparse
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", default="bags/bench_crossroad.mcap")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    from bench_scar_frame import frames_of, node_kernels
    from nodes.scar import FramePipeline, select_links, warm_up
    from nodes.scar_model import load_model
    from runtime.bench import BENCH_BAG, ensure_bag
    from somv2v.world.scenario import load_scenario
    node_kernels()
    frames = frames_of(ensure_bag(args.bag, 5.0, simulate_over=args.bag == BENCH_BAG), args.frames)
    links = select_links(load_scenario(None), "all")
    model = load_model(None, 1)
    pipe = FramePipeline(links, model, threads=1)
    warm_up(pipe, sorted({v for _, a, b in links for v in (a, b)}))
    pairs = sorted({tuple(sorted((a, b))) for _, a, b in links})
    pool = ThreadPoolExecutor(2)
    t = {k: [] for k in ("prepared clouds", "features, 1 thread", "features, 2 threads", "features, 2 threads: CPU",
                         "inference of 9, 1 thread", "inference 5 + 4 in parallel")}

    def timed(key, fn):
        t0 = time.perf_counter()
        out = fn()
        t[key].append(time.perf_counter() - t0)
        return out

    for _ in range(args.repeats):
        for f in frames:
            world = timed("prepared clouds", lambda: {v: pipe.world_points(s) for v, s in f.items()})
            feats = timed("features, 1 thread", lambda: [pipe._features(world, f, a, b) for a, b in pairs])
            c0 = time.process_time()
            timed("features, 2 threads", lambda: list(pool.map(lambda j: pipe._features(world, f, *j), pairs)))
            t["features, 2 threads: CPU"].append(time.process_time() - c0)
            x, b = np.stack([q.maps for q in feats]), np.stack([q.box for q in feats])
            timed("inference of 9, 1 thread", lambda: model.predict(x, b))
            timed("inference 5 + 4 in parallel",
                  lambda: list(pool.map(lambda s: model.predict(x[s], b[s]), (slice(0, None, 2), slice(1, None, 2)))))
    print(f"{len(frames)} frames x {args.repeats}, {len(pairs)} unordered pairs; medians (ms)")
    for k, v in t.items():
        print(f"  {k:<30} {np.median(v) * 1e3:7.2f}")
    f1, f2 = np.median(t["features, 1 thread"]), np.median(t["features, 2 threads"])
    i1, i2 = np.median(t["inference of 9, 1 thread"]), np.median(t["inference 5 + 4 in parallel"])
    print(f"  two threads: features {f1 / f2:.2f}x, inference {i1 / i2:.2f}x")


if __name__ == "__main__":
    main()
