"""Soak: the default launch for a long time, crossing the simulator's loop wrap (1500 snapshots = 150 s).

    .venv/bin/python benchmarks/soak.py                    # 10 minutes (the issue's soak)
    .venv/bin/python benchmarks/soak.py --minutes 3 --sample 10
    .venv/bin/python benchmarks/soak.py --minutes 3 lidar_sim.first_snapshot:=1300   # a wrap every 20 s

Runs `somv2v launch launch/crossroad.yaml` on a private master port and watches it from outside
(runtime.linkwatch: a subscriber to the 18 /links/*/channel topics). Prints, every --sample
seconds, the RSS of every node; and per minute: the rate of the slowest / median link, frames
lost (holes in the stamps a link delivered), dropped / malformed / unheard counts and node counters
(rejected, time_jumps), ChannelStates with NaN, and end-to-end latency p50 / p90 / p99 / max.
At the end: RSS growth per node (last minute against the first minute after warm-up; the goal
is < 5 %), and whether the loop wrap cost anything (time jumps, a gap).
With --faults, tests/fault_injector.py is also run once a minute (1,000 frames).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from runtime import master  # noqa: E402
from runtime.bench import percentiles  # noqa: E402
from runtime.client import all_link_names  # noqa: E402
from runtime.graph import free_port, stop_process  # noqa: E402
from runtime.introspect import topics_table  # noqa: E402
from runtime.linkwatch import LinkWatcher, lost_frames  # noqa: E402


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--sample", type=float, default=10.0, help="seconds between RSS samples")
    ap.add_argument("--launch", default=str(ROOT / "launch" / "crossroad.yaml"))
    ap.add_argument("--faults", action="store_true", help="also fuzz 1,000 frames once a minute")
    ap.add_argument("--json", default=None, help="write the samples and the summary here")
    ap.add_argument("overrides", nargs="*", help="launch overrides, e.g. lidar_sim.first_snapshot:=1300")
    a = ap.parse_args(argv)
    uri = f"tcp://127.0.0.1:{free_port()}"
    env = dict(os.environ, SOMV2V_MASTER_URI=uri)
    log_path = Path(a.json or "/tmp/soak").with_suffix(".launch.log")
    log = open(log_path, "w")
    proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", a.launch, *a.overrides], env=env, stdout=log,
                            stderr=subprocess.STDOUT, cwd=ROOT)
    links = all_link_names()
    samples, minutes = [], []
    try:
        with LinkWatcher(links, uri) as w:
            w.slack = 0.5
            if not w.wait_steady(time.monotonic(), 180):
                print("the pipeline did not start; see", log_path)
                return 1
            t_start = time.monotonic()
            print(f"started; soaking {a.minutes:g} min (launch log: {log_path})", flush=True)
            next_sample, next_minute, minute = t_start, t_start + 60, 0
            names = None
            while time.monotonic() - t_start < a.minutes * 60:
                time.sleep(0.2)
                now = time.monotonic()
                if now >= next_sample:
                    rep = master.request({"op": "list"}, uri, 500) or {"nodes": []}
                    nodes = {n["node"]: n for n in rep["nodes"] if not n["node"].startswith("_")}
                    rss = {name: rss_mib(n["pid"]) for name, n in sorted(nodes.items())}
                    names = names or list(rss)
                    samples.append({"t_s": round(now - t_start, 1), "rss_mib": rss})
                    print(f"t={now - t_start:6.0f} s  RSS MiB  " +
                          "  ".join(f"{k} {v:.0f}" for k, v in rss.items() if v is not None), flush=True)
                    next_sample += a.sample
                if now >= next_minute:
                    t0, t1 = next_minute - 60, next_minute
                    rates = w.rates(t0, t1)
                    lat = percentiles(w.latencies(t0, t1)) if w.latencies(t0, t1) else {}
                    rep = master.request({"op": "list"}, uri, 500) or {"nodes": []}
                    table = topics_table(rep["nodes"])
                    counters = {n["node"]: n.get("counters", {}) for n in rep["nodes"] if n.get("counters")}
                    stamps = [x[1] for l in links for x in list(w.arrivals[l]) if t0 <= x[0] < t1]
                    row = {"minute": minute + 1, "min_hz": min(rates.values()),
                           "stamps_s": [min(stamps) / 1e9, max(stamps) / 1e9] if stamps else None,
                           "median_hz": statistics.median(rates.values()),
                           "lost": sum(lost_frames(list(w.arrivals[l]), t0, t1) for l in links),
                           "dropped": sum(r["dropped"] for r in table.values()),
                           "malformed": sum(r["malformed"] for r in table.values()),
                           "nan": len(w.nan), "counters": counters, "latency_ms": lat}
                    minutes.append(row)
                    ls = (f"p50 {lat['p50']:.1f} p90 {lat['p90']:.1f} p99 {lat['p99']:.1f} max {lat['max']:.1f} ms"
                          if lat else "no data")
                    st = "stamps {:.1f}-{:.1f} s, ".format(*row["stamps_s"]) if stamps else ""
                    print(f"minute {minute + 1}: {st}links {row['min_hz']:.1f}-{row['median_hz']:.1f} Hz (min-median), "
                          f"lost {row['lost']}, dropped {row['dropped']} (cumulative), malformed {row['malformed']}, "
                          f"NaN {row['nan']}, latency {ls}, counters {counters}", flush=True)
                    minute += 1
                    next_minute += 60
                    if a.faults:
                        subprocess.run([sys.executable, str(ROOT / "tests" / "fault_injector.py"), "--master", uri,
                                        "--frames", "1000", "--seed", str(minute)], capture_output=True, timeout=60)
            nan = len(w.nan)
    finally:
        stop_process(proc, 10)
        log.close()
    # RSS growth: the first minute after warm-up (samples in 60-120 s) against the last minute
    growth = {}
    first = [s for s in samples if 60 <= s["t_s"] < 120] or samples[:1]
    last = [s for s in samples if s["t_s"] >= samples[-1]["t_s"] - 60]
    for name in names or []:
        f = [s["rss_mib"].get(name) for s in first if s["rss_mib"].get(name)]
        l = [s["rss_mib"].get(name) for s in last if s["rss_mib"].get(name)]
        if f and l:
            growth[name] = 100 * (statistics.mean(l) / statistics.mean(f) - 1)
    launch_log = log_path.read_text()
    wraps = launch_log.count("time jumped")
    exits = [l for l in launch_log.splitlines() if "exited with code" in l]
    print("RSS growth (last minute vs minute 2): " + ", ".join(f"{k} {v:+.1f} %" for k, v in growth.items()))
    print(f"NaN ChannelStates {nan}; time jumps logged {wraps}; node exits {len(exits)}; "
          f"frames lost {sum(m['lost'] for m in minutes)} over {len(minutes)} minute(s)")
    if a.json:
        Path(a.json).write_text(json.dumps({"samples": samples, "minutes": minutes, "rss_growth_pct": growth,
                                            "nan": nan, "time_jumps_logged": wraps, "exits": exits}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
