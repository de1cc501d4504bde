"""Benchmark: the scar node's work for one frame, stage by stage, on real frames of a LiDAR bag.

    .venv/bin/python benchmarks/bench_scar_frame.py [--bag bags/bench_crossroad.mcap] [--frames 20] [--repeats 3]

In one run, interleaved frame by frame (so background load hits every variant alike), medians in ms:
- features of all links of a frame (9 unordered pairs of the crossroad), with the model's input layers:
  ``reference``: extract_features on each pair's two whole world-frame clouds (the builder's path);
  ``node``: the scar node's path (one prepared cloud per vehicle, height filter before the transform);
  then the node's path split by compiled stage (``stage_split``, a separate pass, so that its timers
  do not touch the two lines above; each stage's median, so the parts need not sum to the median of all): the vehicles' clouds, the VR and box (``vr_box``), the binning, the
  paper's three maps, the fused extra layers (``specular.link_layers``), the wide ray launch
  (``raylaunch.sbr_wide_layers``) and the Python around them;
- ONNX Runtime inference of the frame's batch for session options: intra-op threads 1 / 2, graph
  optimisation basic / all, memory arena on / off, and IOBinding (output bound to a preallocated buffer);
- the arithmetic floor beside them: points touched per frame and the model's GMAC per link
  (needs torch for the MAC count; without it the floor of inference is left out).
"""
import argparse
import collections
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def frames_of(bag, n):
    import msgs
    from runtime.bag import iter_bag
    frames = collections.defaultdict(dict)
    for m in iter_bag(bag):
        s = msgs.decode(m.payload)
        frames[s.header.stamp_ns][s.vehicle] = s
        if len(frames) > n:
            break
    return [frames[k] for k in sorted(frames)][:n]


def node_kernels() -> None:
    """Load the scar node's compiled kernels, as its main() does, or stop: without them the numpy twins
    would be timed instead of what the node runs."""
    from somv2v.scar import features_kernel, raylaunch, specular
    if not (features_kernel.warm_up() and specular.warm_up() and raylaunch.warm_up()):
        raise SystemExit("numba is not installed: the scar node's kernels cannot be timed")


# the node's compiled stages, timed where the feature code calls them (module attribute lookups at call time)
STAGES = (("somv2v.scar.features_kernel", "vr_box", "VR test and extent (vr_box)"),
          ("somv2v.scar.features_kernel", "bin_points", "binning (bin_points)"),
          ("somv2v.scar.features_kernel", "maps3", "the paper's 3 maps (maps3)"),
          ("somv2v.scar.specular", "link_layers", "fused extra layers (specular.link_layers)"),
          ("somv2v.scar.raylaunch", "sbr_wide_layers", "wide ray launch (raylaunch.sbr_wide_layers)"))


def stage_split(frames, pipe, pairs, repeats) -> dict:
    """Median ms a frame of each of STAGES in the node's feature path, the clouds, and the rest (Python
    between the stages), by wrapping the stage functions for this pass only."""
    import importlib
    acc = collections.Counter()
    saved = []

    def timed(fn, key):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                acc[key] += time.perf_counter() - t0
        return wrapper

    for mod, name, label in STAGES:
        m = importlib.import_module(mod)
        saved.append((m, name, getattr(m, name)))
        setattr(m, name, timed(getattr(m, name), label))
    per = collections.defaultdict(list)
    try:
        for _ in range(repeats):
            for scans in frames:
                acc.clear()
                t0 = time.perf_counter()
                world = {v: pipe.world_points(s) for v, s in scans.items()}
                t1 = time.perf_counter()
                for a, b in pairs:
                    pipe._features(world, scans, a, b)
                t2 = time.perf_counter()
                per["vehicle clouds (VehicleCloud.from_scan)"].append(t1 - t0)
                for _, _, label in STAGES:
                    per[label].append(acc[label])
                per["rest (Python between the stages)"].append(t2 - t1 - sum(acc.values()))
                per["all (clouds + pairs)"].append(t2 - t0)
    finally:
        for m, name, fn in saved:
            setattr(m, name, fn)
    return {k: float(np.median(v) * 1e3) for k, v in per.items()}


def sessions(path):
    import onnxruntime as ort
    out = {}
    for threads in (1, 2):
        for level, lname in ((ort.GraphOptimizationLevel.ORT_ENABLE_BASIC, "basic"),
                             (ort.GraphOptimizationLevel.ORT_ENABLE_ALL, "all")):
            for arena in (True, False):
                o = ort.SessionOptions()
                o.intra_op_num_threads, o.inter_op_num_threads = threads, 1
                o.graph_optimization_level = level
                o.enable_cpu_mem_arena = arena
                o.add_session_config_entry("session.intra_op.allow_spinning", "0")
                o.log_severity_level = 3
                out[f"threads={threads} opt={lname} arena={'on' if arena else 'off'}"] = ort.InferenceSession(
                    str(path), o, providers=["CPUExecutionProvider"])
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", default="bags/bench_crossroad.mcap")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--model", default=None)
    args = ap.parse_args()
    from nodes.scar import FramePipeline, select_links
    from nodes.scar_model import load_model
    from runtime.bench import BENCH_BAG, ensure_bag
    from somv2v.scar.features import FeatureConfig, extract_features
    from somv2v.world.lidar import sensor_to_world
    from somv2v.world.scenario import load_scenario

    node_kernels()
    print("numba kernels: loaded (features, fused layers, ray launch)")
    frames = frames_of(ensure_bag(args.bag, 5.0, simulate_over=args.bag == BENCH_BAG), args.frames)
    model = load_model(args.model, 1)
    links = select_links(load_scenario(None), "all")
    pipe = FramePipeline(links, model, threads=1)
    pairs = sorted({tuple(sorted((tx, rx))) for _, tx, rx in links})
    cfg = FeatureConfig()

    def reference(scans):
        world = {v: sensor_to_world(s.points, s.pose) for v, s in scans.items()}
        return [extract_features(world[a], world[b], scans[a].pose[:3], scans[b].pose[:3], cfg, layers=model.layers)
                for a, b in pairs]

    def node(scans):
        world = {v: pipe.world_points(s) for v, s in scans.items()}
        return [pipe._features(world, scans, a, b) for a, b in pairs]

    batch = np.stack([f.maps for f in node(frames[0])])
    sess = sessions(model.path)
    name_in, name_out = model.input_name, model.output_name

    def run_plain(s):
        return lambda: s.run([name_out], {name_in: batch})

    def run_bound(s):
        import onnxruntime as ort
        out = ort.OrtValue.ortvalue_from_numpy(np.empty((len(batch), 10, 10), np.float32))
        io = s.io_binding()
        io.bind_cpu_input(name_in, batch)
        io.bind_ortvalue_output(name_out, out)
        return lambda: s.run_with_iobinding(io)

    infer = {k: run_plain(s) for k, s in sess.items()}
    infer["threads=1 opt=all arena=on iobinding"] = run_bound(sess["threads=1 opt=all arena=on"])
    infer["threads=2 opt=all arena=on iobinding"] = run_bound(sess["threads=2 opt=all arena=on"])
    for f in infer.values():
        f(), f()
    t = collections.defaultdict(list)
    for _ in range(args.repeats):
        for scans in frames:
            for name, fn in (("features reference", reference), ("features node", node)):
                t0 = time.perf_counter()
                fn(scans)
                t[name].append(time.perf_counter() - t0)
            for name, fn in infer.items():
                t0 = time.perf_counter()
                fn()
                t["infer " + name].append(time.perf_counter() - t0)
    split = stage_split(frames, pipe, pairs, args.repeats)
    n_pts = np.median([sum(len(s.points) for s in f.values()) for f in frames])
    print(f"{len(frames)} frames x {args.repeats}, {len(pairs)} unordered pairs, {len(batch)} maps a batch, "
          f"{n_pts:.0f} points a frame, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for name, v in t.items():
        print(f"  {name:<44} {np.median(v) * 1e3:7.2f} ms")
    print(f"  the node's features by stage (layers {'+'.join(model.layers) or 'none'}), ms a frame:")
    for name, v in split.items():
        print(f"    {name:<42} {v:7.2f}")
    try:
        from somv2v.scar.segnet import build, count_macs
        # the model's own network (its metadata's config: variant, input layers, head), not a default variant
        config = model.metadata.get("config")
        gmac = count_macs(build(config if isinstance(config, dict) else "w8-d10")) / 1e9
        from runtime.bench_floor import machine_peak
        peak = machine_peak()["gflops"]
        print(f"  floor of inference: {gmac:.3f} GMAC a link x {len(batch)} = {gmac * len(batch):.2f} GMAC "
              f"= {gmac * len(batch) * 2 / peak * 1e3:.1f} ms at this machine's {peak:.0f} GFLOP/s (float32 GEMM)")
    except ImportError:
        print("  floor of inference: needs torch (the train extra) for the MAC count")
    print(f"  floor of features: ~{n_pts * 2 * 4:.0f} point-pair visits (each vehicle in ~{2 * len(pairs) / 6:.0f} pairs)")


if __name__ == "__main__":
    main()
