"""Peak memory of reading a bag for replay: streamed (what `replay` does now) against loaded whole (what it did).

    .venv/bin/python benchmarks/replay_memory.py                 # simulates a 5 s bag of the six link vehicles
    .venv/bin/python benchmarks/replay_memory.py --bag my.mcap

Each way runs in a fresh process; its peak RSS (ru_maxrss) is reported above that of a process that imports the
same modules and reads nothing.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHILD = r"""
import resource, sys
sys.path.insert(0, {root!r})
import msgs
from nodes.replay import messages
from runtime.bag import read_bag
n = 0
if {mode!r} == "none":
    pass
elif {mode!r} == "streamed":
    for _ in messages({bag!r}):
        n += 1
else:
    rows = [msgs.decode(m.payload) for m in read_bag({bag!r})]   # the old load_schedule: every message at once
    n = len(rows)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(n, peak / 1024)
"""


def run(mode, bag):
    out = subprocess.run([sys.executable, "-c", CHILD.format(root=str(ROOT), mode=mode, bag=str(bag))],
                         capture_output=True, text=True, check=True).stdout.split()
    return int(out[0]), float(out[1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", default=None)
    ap.add_argument("--seconds", type=float, default=5.0)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        bag = a.bag
        if bag is None:
            sys.path.insert(0, str(ROOT))
            from nodes.lidar_sim import simulate_to_bag
            bag = Path(tmp) / "sim.mcap"
            simulate_to_bag(bag, seconds=a.seconds)
        size = Path(bag).stat().st_size / 2**20
        _, base = run("none", bag)
        for mode in ("streamed", "loaded"):
            n, mib = run(mode, bag)
            print(f"{mode:>8}: {n} messages, peak RSS +{mib - base:.0f} MiB over {base:.0f} MiB "
                  f"(bag {size:.0f} MiB on disk)")


if __name__ == "__main__":
    main()
