"""Benchmark: ONNX Runtime's graph optimisation levels on the shipped ScaR model, one thread.

    .venv/bin/python benchmarks/bench_ort_layout.py [--model M.onnx] [--rows 9] [--repeats 15]

Why: the w8 network's 8-channel layers are padded to 16 by the NCHWc layout that level `all`
applies (docs/streaming.md); this checks that `all` still beats `extended` and `all` without the
NchwcTransformer on this machine. The three sessions run in turn, repeat by repeat, on the same
sparse random input; prints each one's largest difference from `all` and its median time and ratio.
"""
import argparse
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def session(path, level, disabled=None):
    import onnxruntime as ort
    o = ort.SessionOptions()
    o.intra_op_num_threads = o.inter_op_num_threads = 1
    o.add_session_config_entry("session.intra_op.allow_spinning", "0")  # as the scar node
    o.graph_optimization_level = level
    kw = {"disabled_optimizers": disabled} if disabled else {}
    return ort.InferenceSession(str(path), o, providers=["CPUExecutionProvider"], **kw)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=str(ROOT / "somv2v/data/scar_default.onnx"))
    ap.add_argument("--rows", type=int, default=9, help="batch rows (the crossroad's 9 unordered pairs)")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    import onnxruntime as ort
    lv = ort.GraphOptimizationLevel
    arms = {"all": session(args.model, lv.ORT_ENABLE_ALL), "extended": session(args.model, lv.ORT_ENABLE_EXTENDED),
            "all without NchwcTransformer": session(args.model, lv.ORT_ENABLE_ALL, ["NchwcTransformer"])}
    inp = arms["all"].get_inputs()[0]
    rng = np.random.default_rng(0)
    shape = (args.rows, inp.shape[1], 80, 80)
    x = (rng.random(shape, dtype=np.float32) * (rng.random(shape) < 0.1)).astype(np.float32)  # sparse, as the maps
    ref = arms["all"].run(None, {inp.name: x})[0]
    times = {k: [] for k in arms}
    for _ in range(args.repeats):
        for k, s in arms.items():
            t0 = time.perf_counter()
            s.run(None, {inp.name: x})
            times[k].append(time.perf_counter() - t0)
    base = statistics.median(times["all"])
    for k, s in arms.items():
        diff = float(np.abs(s.run(None, {inp.name: x})[0] - ref).max())
        med = statistics.median(times[k])
        print(f"{k:30s} median {1e3 * med:6.2f} ms  ratio {med / base:.2f}  max |diff| vs all {diff:.2e}")


if __name__ == "__main__":
    main()
