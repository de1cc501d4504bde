"""Why ScaR inference takes longer in the running graph than in a loop (issue 13, item 2)

    .venv/bin/python benchmarks/bench_infer_cold.py [--model somv2v/data/scar_default.onnx] [--repeats 20]

The scar node calls ONNX Runtime once per frame, 100 ms apart, on a batch of the 9 unordered pairs
of the crossroad. A benchmark loop calls it back to back. This times one batch, for 1 and 2
intra-op threads (no spinning, as the node's sessions), after each of: nothing (back to back),
100 ms of sleep (the machine idle in between), 100 ms of a busy loop, and 100 ms of a loop that
streams 32 MB through the caches. Medians and p90, interleaved call by call.
"""
import argparse
import time

import numpy as np


def session(path, threads):
    import onnxruntime as ort
    o = ort.SessionOptions()
    o.intra_op_num_threads, o.inter_op_num_threads = threads, 1
    o.add_session_config_entry("session.intra_op.allow_spinning", "0")
    o.log_severity_level = 3
    return ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    from somv2v.scar.infer import DEFAULT_MODEL
    path = str(args.model or DEFAULT_MODEL)
    sessions = {t: session(path, t) for t in (1, 2)}
    inp = sessions[1].get_inputs()[0]
    x = np.random.default_rng(0).random((9, inp.shape[1], 80, 80), np.float32)
    junk = np.random.default_rng(1).random(4_000_000)

    def before(kind):
        t0 = time.perf_counter()
        if kind == "sleep 100 ms":
            time.sleep(0.1)
        elif kind == "busy 100 ms":
            while time.perf_counter() - t0 < 0.1:
                pass
        elif kind == "cache churn 100 ms":
            while time.perf_counter() - t0 < 0.1:
                junk.__imul__(1.0000001)

    kinds = ("back to back", "sleep 100 ms", "busy 100 ms", "cache churn 100 ms")
    for s in sessions.values():
        for _ in range(3):
            s.run(None, {inp.name: x})
    times = {(t, k): [] for t in sessions for k in kinds}
    for _ in range(args.repeats):
        for k in kinds:
            for t, s in sessions.items():
                before(k)
                t0 = time.perf_counter()
                s.run(None, {inp.name: x})
                times[(t, k)].append((time.perf_counter() - t0) * 1e3)
    import os
    print(f"{path}: one batch of 9 links; median (p90) ms of {args.repeats}; load average {os.getloadavg()[0]:.2f}")
    for k in kinds:
        print(f"  after {k:<20} " + "   ".join(f"{t} thread{'s' if t > 1 else ''} {np.median(times[(t, k)]):5.1f} "
                                            f"({np.percentile(times[(t, k)], 90):5.1f})" for t in sessions))


if __name__ == "__main__":
    main()
