"""Decode cost of hostile payloads: time and peak memory per message, per kind (issue 15).

    PYTHONPATH=. python benchmarks/bus_fuzz.py [--frames 10000] [--seed 0]

Runs msgs.decode over msgs.fuzz.corpus (the same frames tests/test_bus_fuzz.py sends over
the bus) and prints, per kind: count, accepted, decode time p50 / p99 / max (ms), peak
Python memory max (tracemalloc, KiB) and the largest payload (KiB). Time and memory are
measured in separate passes (tracemalloc slows decoding). The figures depend on the
machine's load; the memory ones do not.
"""
from __future__ import annotations

import argparse
import collections
import time
import tracemalloc

import msgs
from msgs.fuzz import corpus


def _pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    frames = [(k, f[1]) for k, f, _ in corpus(args.frames, args.seed) if len(f) == 2]
    times, peaks, sizes = collections.defaultdict(list), collections.defaultdict(list), collections.defaultdict(int)
    accepted = collections.Counter()
    for kind, payload in frames:
        t0 = time.perf_counter()
        try:
            msgs.decode(payload)
            accepted[kind] += 1
        except msgs.MessageError:
            pass
        times[kind].append((time.perf_counter() - t0) * 1e3)
        sizes[kind] = max(sizes[kind], len(payload))
    for kind, payload in frames:
        tracemalloc.start()
        try:
            msgs.decode(payload)
        except msgs.MessageError:
            pass
        peaks[kind].append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    print(f"{'kind':<13}{'count':>7}{'accepted':>9}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}"
          f"{'peak KiB':>11}{'max size KiB':>14}")
    for kind in sorted(times):
        t = times[kind]
        print(f"{kind:<13}{len(t):>7}{accepted[kind]:>9}{_pct(t, .5):>9.3f}{_pct(t, .99):>9.3f}{max(t):>9.3f}"
              f"{max(peaks[kind]) / 1024:>11.1f}{sizes[kind] / 1024:>14.1f}")
    allt = [x for t in times.values() for x in t]
    print(f"all {len(allt)} messages: decode p50 {_pct(allt, .5):.3f} ms, p99 {_pct(allt, .99):.3f} ms, "
          f"max {max(allt):.3f} ms; peak memory max {max(max(p) for p in peaks.values()) / 1024:.1f} KiB "
          f"(largest payload {max(sizes.values()) / 1024:.1f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
