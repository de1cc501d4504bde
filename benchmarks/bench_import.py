"""Benchmark: `somv2v bag import` speed, as seconds of log per second of import ("x real time").

    .venv/bin/python benchmarks/bench_import.py [--seconds 30] [--vehicles 6] [--formats ros2-mcap,ros2-sqlite3,ros1,pcd,kitti]

The input: the shipped 16-channel LiDAR (16 rings, 24,000 rays per sweep, ~20,000 returns) on the
link vehicles, 10 Hz. One second of scans is simulated (not timed) and written again and again
with shifted stamps and poses into each format, with the formats' own writers (tests/io_fixtures.py):
a ROS 2 bag (mcap and sqlite3) and a ROS 1 bag of sensor_msgs/PointCloud2 in a Velodyne driver's
padded layout with nav_msgs/Odometry, a PCD folder (pypcd4), a KITTI odometry sequence. Timed: the
import alone (read + decode + align + write the somv2v bag), end to end, best of --repeat runs.
Printed: wall time and CPU time (user + system of this process) of the best run, as x real time.
The goal (issue 12) is >= 20x real time for a 16-channel bag.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests import io_fixtures as fx  # noqa: E402


def repeated(native, seconds):
    """The simulated second again and again: stamps shifted, poses moved on by the velocity."""
    n = len(next(iter(native.values())))
    out = {v: [] for v in native}
    k = 0
    while k < int(round(seconds * 10)):
        for i in range(n):
            if k >= int(round(seconds * 10)):
                break
            for v, ss in native.items():
                s = ss[i]
                lap = k // n
                pose = s.pose.copy()
                pose[:3] += s.velocity * lap * n * 0.1
                out[v].append(replace(s, stamp_ns=k * 100_000_000, snapshot=k + 1, pose=pose))
            k += 1
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--vehicles", default="1,6", help="bags of this many 16-channel LiDARs (comma-separated)")
    ap.add_argument("--compression", default="none", choices=["zstd", "lz4", "none"],
                    help="of the output bag (default: the import's, none)")
    ap.add_argument("--formats", default="ros2-mcap,ros2-sqlite3,ros1,pcd,kitti")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    for n in [int(x) for x in args.vehicles.split(",")]:
        run(args, n)


def run(args, n_vehicles):
    from runtime.bag_import import ImportOptions, import_log
    vehicles = tuple(f"Car{i + 1}" for i in range(n_vehicles))
    t = time.perf_counter()
    native = fx.simulated(vehicles, 10)
    scans = repeated(native, args.seconds)
    n_pts = sum(len(s.points) for ss in scans.values() for s in ss)
    print(f"\ninput: {n_vehicles} vehicle(s) x {len(scans['Car1'])} sweeps of the 16-channel LiDAR "
          f"({n_pts / len(scans['Car1']) / n_vehicles:,.0f} points a sweep), {args.seconds:g} s of log "
          f"(simulated in {time.perf_counter() - t:.1f} s); output compression {args.compression}")
    tmp = Path(tempfile.mkdtemp(prefix="bench_import_"))
    rmap = ",".join(f"/{v}/points={v}" for v in vehicles)
    omap = ",".join(f"/{v}/odom={v}" for v in vehicles)
    try:
        for fmt in args.formats.split(","):
            d = tmp / fmt
            d.mkdir()
            if fmt.startswith("ros"):
                version, storage = (1, "bag") if fmt == "ros1" else (2, fmt.split("-")[1])
                src = fx.write_rosbag(d / ("in.bag" if version == 1 else "in"), scans, version, storage, "odom")
                inputs = [str(src)]
                opt = ImportOptions(topic_map=rmap, odom_map=omap, mount="0.3,0,1.2")
            elif fmt == "pcd":
                inputs = [f"{fx.write_pcd_folder(d / v, scans[v])}={v}" for v in vehicles]
                opt = ImportOptions()
            elif fmt == "kitti":
                inputs = []
                for v in vehicles:
                    seq, _ = fx.write_kitti_odometry(d / v, scans[v])
                    inputs.append(f"{seq}={v}")
                opt = ImportOptions()
            else:
                raise SystemExit(f"unknown format {fmt}")
            opt.compression = args.compression
            size = sum(p.stat().st_size for p in d.rglob("*") if p.is_file())
            best, best_cpu = None, None
            for r in range(args.repeat):
                out = d / f"out{r}.mcap"
                t0, c0 = time.perf_counter(), time.process_time()
                res = import_log(inputs, out, opt)
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
                best = dt if best is None else min(best, dt)
                best_cpu = dc if best_cpu is None else min(best_cpu, dc)
            print(f"{fmt:<13} {size / 1e6:7.1f} MB in  {res['scans']:5d} scans  wall {best:6.2f} s = "
                  f"{res['log_seconds'] / best:6.1f}x real time  |  CPU {best_cpu:6.2f} s = "
                  f"{res['log_seconds'] / best_cpu:6.1f}x real time  ({best_cpu / res['scans'] * 1e3:.2f} ms CPU a scan)")
        print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: wall times include waiting for a core; "
              "CPU times are what one free core gives)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
