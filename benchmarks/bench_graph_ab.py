"""A/B of the whole 18-link graph: this tree against another git revision, runs interleaved (issue 13).

    .venv/bin/python benchmarks/bench_graph_ab.py --base 757e1fd [--runs 4] [--seconds 20] [--json out.json]

The host's speed moves by 2x within minutes here, and a 5-s run's p99 is its worst frame or two, so a
change is judged on interleaved pairs of longer runs. The base revision is checked out into a temporary
git worktree (the bag is shared); each run starts the graph of one tree (`runtime.graph.GraphRun`, the
bench's scar + 2 channel workers), replays ``--seconds`` of the bench bag and collects every
ChannelState. Printed per run: states, end-to-end p50 / p90 / p99 / max (ms), the channel workers'
batch sizes (a frame split over two batches shows as sizes below 9), and the p50 of the stages both
trees time; then the median over the runs of each arm.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAGES = ("scar.publish", "channel.wait", "channel.model", "channel.publish")


def one_run(seconds: float) -> dict:
    """In the tree on sys.path[0]: one graph run, its figures."""
    from runtime.bench import BENCH_BAG, ensure_bag, plan
    from runtime.graph import GraphRun
    scenario, links, sw, cw = plan(18, None, None)
    bag = ensure_bag(BENCH_BAG, seconds, scenario, simulate_over=True)
    with GraphRun(links, channel_procs=cw, scar_workers=sw, scenario=scenario) as g:
        g.wait_ready()
        rp = g.replay(bag, duration=seconds)
        rec = g.collect(rp)
        rp.wait(5)
    lat = sorted(r.latency_ms for r in rec)

    def q(v, p):
        v = sorted(v)
        return v[min(len(v) - 1, int(len(v) * p))] if v else float("nan")
    return {"states": len(rec), "p50": q(lat, .5), "p90": q(lat, .9), "p99": q(lat, .99), "max": lat[-1] if lat else None,
            "batches": dict(sorted(collections.Counter(int(r.timings_ms.get("channel.batch_size", 0))
                                                         for r in rec).items())),
            "stages_p50": {k: q([r.timings_ms[k] for r in rec if k in r.timings_ms], .5) for k in STAGES}}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", help="git revision to compare against (required unless --one)")
    ap.add_argument("--runs", type=int, default=4, help="pairs of runs (base, this tree), interleaved")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--json", default=None)
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)   # a child: one run, JSON on stdout
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_run(args.seconds)))
        return
    if not args.base:
        sys.exit("bench_graph_ab: --base REV is required")
    if args.runs < 1 or args.seconds <= 0:
        sys.exit("bench_graph_ab: --runs must be >= 1 and --seconds > 0")
    with tempfile.TemporaryDirectory(prefix="somv2v_ab_") as tmp:
        base = Path(tmp) / "base"
        r = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base],
                           capture_output=True, text=True)
        if r.returncode:
            sys.exit(f"bench_graph_ab: cannot check out {args.base}: {r.stderr.strip().splitlines()[-1]}")
        try:
            (base / "bags").mkdir(exist_ok=True)
            for bag in (ROOT / "bags").glob("*.mcap"):
                (base / "bags" / bag.name).symlink_to(bag)
            arms = {f"base {args.base}": base, "this tree": ROOT}
            out = {k: [] for k in arms}

            def run(name, tree, seconds):
                env = dict(os.environ, PYTHONPATH=str(tree))
                # the script of this tree, run in the other tree: the measurement is the same code in both
                p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--one", "--seconds", str(seconds)],
                                   cwd=tree, env=env, capture_output=True, text=True)
                if p.returncode:
                    sys.exit(f"bench_graph_ab: a run of {name} failed: {p.stderr.strip()[-500:]}")
                return json.loads(p.stdout.strip().splitlines()[-1])
            # a fresh worktree compiles its numba kernels on first use (numpy stands in meanwhile): one
            # untimed short run of each arm first
            for name, tree in arms.items():
                run(name, tree, 2.0)
            for i in range(args.runs):
                for name, tree in arms.items():
                    res = run(name, tree, args.seconds)
                    out[name].append(res)
                    st = " ".join(f"{k} {v:.2f}" for k, v in res["stages_p50"].items() if v == v)
                    print(f"run {i + 1} {name:<16} states {res['states']} p50 {res['p50']:.1f} p90 {res['p90']:.1f} "
                          f"p99 {res['p99']:.1f} max {res['max']:.1f}  batches {res['batches']}  {st}", flush=True)
            for name, runs in out.items():
                print(f"median of {len(runs)} runs, {name:<16} " + " ".join(
                    f"{k} {statistics.median(r[k] for r in runs):.1f}" for k in ("p50", "p90", "p99", "max"))
                    + "  (p99 of each run: " + ", ".join(f"{r['p99']:.1f}" for r in runs) + ")")
            if args.json:
                Path(args.json).write_text(json.dumps({"base": args.base, "seconds": args.seconds, "runs": out}, indent=1))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], capture_output=True)


if __name__ == "__main__":
    main()
