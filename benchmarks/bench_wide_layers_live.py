"""Benchmark: what each wide ray layer costs the live scar node's frame, in place of the default's (issue 10/13).

    .venv/bin/python benchmarks/bench_wide_layers_live.py [--repeats 7] [--json F]

The scar node's own FramePipeline (two feature threads, split inference, the threads pinned as the node
pins them on a 2-core machine) on four real simulated LiDAR frames of the shipped crossroad (high VTD,
snapshots 1 / 400 / 800 / 1200; its 18 links, 9 pairs), with a stand-in model that returns zeros, so only
the features are timed: the default's layers with each wide layer in place of ``sbr_wide_fast``, and
without ``specular2``. Interleaved set by set within each repeat; medians of the per-frame wall and CPU.

Why this and not ``layer_roc.py``'s "ms a link": that times one link at a time on held-out validation
links, whose boxes and clouds are not the crossroad's; on the node's frames the launch grid's size
counts for much more (``sbr_wide_halfrays``: 0.78 against 0.68 ms a link there, 1.5x the features here).
"""
from __future__ import annotations

import argparse
import json
import os

DEFAULT = ("specular", "specular2", "sbr_wide_fast", "antennas", "excess")
SETS = {"default (sbr_wide_fast)": DEFAULT,
        "sbr_wide": ("specular", "specular2", "sbr_wide", "antennas", "excess"),
        "sbr_wide_halfrays": ("specular", "specular2", "sbr_wide_halfrays", "antennas", "excess"),
        "sbr_wide_coarse": ("specular", "specular2", "sbr_wide_coarse", "antennas", "excess"),
        "sbr_wide_coarse_fast": ("specular", "specular2", "sbr_wide_coarse_fast", "antennas", "excess"),
        "default without specular2": ("specular", "sbr_wide_fast", "antennas", "excess")}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    from bench_scar_layers import ZeroModel   # this script's folder is on sys.path
    from bench_scar_models import crossroad_frames, time_pipelines
    from nodes.scar import FramePipeline, resolve_pin_threads
    from somv2v.scar import features_kernel, raylaunch, specular
    features_kernel.warm_up(), specular.warm_up(), raylaunch.warm_up()
    print("load average at the start (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    frames, links = crossroad_frames()
    pin = resolve_pin_threads("auto", 2)
    pipes = {k: FramePipeline(links, ZeroModel(v), threads=2, split_infer=True, pin_threads=pin) for k, v in SETS.items()}
    med, runs = time_pipelines(pipes, frames, args.repeats)
    base = med["default (sbr_wide_fast)"]
    print(f"scar features of 18 links (9 pairs), 2 feature threads (pinned: {pin}), split inference, {len(frames)} real "
          f"frames, a zero model, median of {args.repeats} (ms per frame)")
    for k, (w, c) in med.items():
        print(f"  {k:28s} wall {w:6.1f} ({w / base[0]:.2f})  CPU {c:6.1f} ({c / base[1]:.2f})")
    print("load average at the end (1/5/15 min):", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"ms_per_frame": {k: {"wall": w, "cpu": c} for k, (w, c) in med.items()}, "runs": runs,
                       "pinned": pin, "repeats": args.repeats}, fh, indent=1)


if __name__ == "__main__":
    main()
