"""Benchmark: the scar node's whole frame (features + inference) on several layouts, in one process.

    .venv/bin/python benchmarks/bench_scar_layouts.py [SCENARIO.yaml ...] [--model M.onnx] [--repeats 5]

Real time has to hold on layouts the shipped numbers were not taken on. For the shipped crossroad and each
given scenario (default: the held-out validation scenes in scenarios/reference/val), the scar node's
FramePipeline for the scenario's links (high VTD, reverse twins reused, split inference, 2 feature threads)
runs on four simulated frames spread over the scenario; the layouts run in turn, repeat by repeat, so that
background load hits all alike. Prints per layout the median wall and process CPU time a frame, the ratio to
the crossroad's, and the mean points of a scan.
"""
import argparse
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def layout_frames(scenario, n_frames: int = 4):
    from nodes.lidar_sim import Sim, to_msg
    from nodes.scar import select_links
    sim = Sim(scenario, vtd="high")
    snaps = np.linspace(1, sim.scenario.snapshots, n_frames + 2)[1:-1].round().astype(int)
    frames = [{s.vehicle: to_msg(s, 0) for s in sim.scans(int(k))} for k in snaps]
    points = float(np.mean([len(m.points) for f in frames for m in f.values()]))
    return frames, select_links(sim.scenario, "all"), points


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*", default=sorted(str(p) for p in (ROOT / "scenarios/reference/val").glob("*.yaml")))
    ap.add_argument("--model", default=None, help="ONNX model (default: the shipped one)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    from bench_scar_models import time_pipelines   # this script's folder is on sys.path

    from nodes.scar import FramePipeline
    from somv2v.scar import features_kernel, raylaunch, specular
    from somv2v.scar.infer import ScarModel
    model = ScarModel.load(args.model)
    features_kernel.warm_up(), specular.warm_up(), raylaunch.warm_up()
    print("load average at the start (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    layouts = {"crossroad (shipped)": None, **{Path(s).stem: s for s in args.scenarios}}
    frames, pipes, points = {}, {}, {}
    for name, sc in layouts.items():
        frames[name], links, points[name] = layout_frames(sc)
        pipes[name] = (FramePipeline(links, model, threads=2, split_infer=True), len(links))
    res = {k: [] for k in layouts}
    for _ in range(args.repeats):
        for name in layouts:
            # time_pipelines warms up on the first frame again: cheap, and each layout is measured alike
            m, _runs = time_pipelines({name: pipes[name][0]}, frames[name], 1)
            res[name].append(m[name])
    med = {k: (float(np.median([r[0] for r in v])), float(np.median([r[1] for r in v]))) for k, v in res.items()}
    base = med["crossroad (shipped)"]
    print(f"scar frame, model {Path(model.path).name}, 2 feature threads, split inference, 4 frames a layout, "
          f"median of {args.repeats} (ms per frame)")
    for name, (wall, cpu) in med.items():
        print(f"  {name:22s} {pipes[name][1]:3d} links  scan {points[name]:8.0f} points  wall {wall:6.1f} "
              f"({wall / base[0]:.2f})  CPU {cpu:6.1f} ({cpu / base[1]:.2f})")
    print("load average at the end (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
