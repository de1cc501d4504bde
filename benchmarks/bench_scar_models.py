"""Benchmark: the scar node's whole frame (features + inference) for several ONNX models, in one process.

    .venv/bin/python benchmarks/bench_scar_models.py [MODEL.onnx ...] [--repeats 7] [--threads 2]

The scar node's FramePipeline (the 18 links of the shipped crossroad, reverse twins reused, split
inference, ``--threads`` feature threads) on real simulated LiDAR frames (snapshots 1, 400, 800, 1200,
high VTD), every model's pipeline run in turn, repeat by repeat, so that background load hits all
alike. Prints per model the median wall time and process CPU time per frame, and the ratio to the
first model's. Default models: the shipped ``scar_default.onnx`` and ``scar_wide.onnx``.
"""
import argparse
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SNAPSHOTS = (1, 400, 800, 1200)


def crossroad_frames():
    """(the scans of each of SNAPSHOTS of the shipped crossroad, high VTD, as the scar node gets them; its
    links)."""
    from nodes.lidar_sim import Sim, to_msg
    from nodes.scar import select_links
    sim = Sim(vtd="high")
    return ([{s.vehicle: to_msg(s, 0) for s in sim.scans(k)} for k in SNAPSHOTS],
            select_links(sim.scenario, "all"))


def time_pipelines(pipes: dict, frames, repeats: int) -> tuple[dict, dict]:
    """({name: (median wall ms, median process CPU ms) per frame}, {name: [(wall, CPU) of each repeat]}): each
    FramePipeline warmed up on the first frame, then run over all the frames in turn, repeat by repeat
    (background load hits all alike)."""
    for p in pipes.values():
        p.run(frames[0], 0)   # warm-up (first frame: symmetry check, ONNX Runtime arenas)
    res = {k: [] for k in pipes}
    for _ in range(repeats):
        for k, p in pipes.items():
            w0, c0 = time.perf_counter(), time.process_time()
            for f in frames:
                p.run(f, 0)
            res[k].append(((time.perf_counter() - w0) * 1e3 / len(frames), (time.process_time() - c0) * 1e3 / len(frames)))
    return {k: (float(np.median([r[0] for r in v])), float(np.median([r[1] for r in v]))) for k, v in res.items()}, res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="*", default=[str(ROOT / "somv2v/data/scar_default.onnx"),
                                                  str(ROOT / "somv2v/data/scar_wide.onnx")])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    from nodes.scar import FramePipeline
    from somv2v.errors import SomError
    from somv2v.scar import features_kernel, raylaunch, specular
    from somv2v.scar.infer import ScarModel
    try:
        models = {m: ScarModel.load(m) for m in args.models}
    except SomError as e:
        raise SystemExit(f"bench_scar_models: {e}")
    features_kernel.warm_up(), specular.warm_up(), raylaunch.warm_up()
    print("load average at the start (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    frames, links = crossroad_frames()
    pipes = {m: FramePipeline(links, models[m], threads=args.threads, split_infer=True) for m in models}
    med, _ = time_pipelines(pipes, frames, args.repeats)
    print(f"scar frame of 18 links (9 pairs), {args.threads} feature threads, split inference, {len(frames)} real "
          f"frames, median of {args.repeats} (ms per frame)")
    first = None
    for m, (wall, cpu) in med.items():
        first = first or (wall, cpu)
        print(f"  {Path(m).name:24s} layers {'+'.join(models[m].layers):48s} wall {wall:6.1f} ({wall / first[0]:.2f})"
              f"  CPU {cpu:6.1f} ({cpu / first[1]:.2f})")
    print("load average at the end (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
