"""The arithmetic floor of each stage of `somv2v bench`, printed beside the measurement (issue 13).

A floor is what the stage's arithmetic and data movement would cost at this machine's measured
peak, with no overhead at all: a lower bound to compare against, not a target. Estimates:
- machine: float32 GEMM GFLOP/s on all cores (numpy's BLAS) and memcpy GB/s, measured here;
- scar.features: each prepared point of the pair's two clouds visited once for the VR test
  (two distances and a compare, ~20 flops) and the kept ones binned (~10): 30 flops a point,
  on one core (a pair is one task); scar.feat_frame: all pairs, on all cores;
- scar.infer: 2 x the model's MACs per link x the frame's unique pairs, on all cores;
- scar.wait: the frame's LidarScan bytes copied twice (send, receive);
- channel.model: ~200 flops per path of each link of the worker (one batch), on one core (~0);
- channel.wait: the link's ScattererMap bytes copied twice (the worker's links are one batch);
- delivery: a ChannelState's bytes copied twice;
- scar.publish: the last map of a scar worker's burst (its share of the links) waits for every map before
  it, each copied twice (into its message, into the socket); channel.publish: the same for a worker's states;
- end_to_end: the critical path, scar.wait + scar.total + scar.publish + channel.wait + channel.model +
  channel.publish + delivery.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

FLOPS_PER_POINT = 30.0
FLOPS_PER_PATH = 200.0


def machine_peak(repeats: int = 5) -> dict:
    """float32 GEMM GFLOP/s (all cores) and memcpy GB/s, best of ``repeats``."""
    n = 1024
    a = np.random.default_rng(0).random((n, n), np.float32)
    b = a.copy()
    a @ b
    best = min(_timed(lambda: a @ b) for _ in range(repeats))
    src = np.ones(32 * 2**20 // 8)
    dst = np.empty_like(src)
    np.copyto(dst, src)
    best_copy = min(_timed(lambda: np.copyto(dst, src)) for _ in range(repeats))
    return {"gflops": 2 * n**3 / best / 1e9, "copy_gbs": src.nbytes / best_copy / 1e9, "cores": usable_cores()}


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity mask: a container's cpuset, taskset), which the GEMM above
    ran on: os.cpu_count() is the host's, and made the per-core floors 2-8x too high (a measurement review)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def gmac_per_link(model=None) -> float | None:
    """The model's GMAC per link: ONNX metadata ``gmac_per_link``, else the shipped bench table by variant."""
    from nodes.scar_model import load_model
    m = load_model(model, 1)
    if "gmac_per_link" in m.metadata:
        return float(m.metadata["gmac_per_link"])
    cfg = m.metadata.get("config")
    variant = cfg.get("name") if isinstance(cfg, dict) else None
    table = Path(__file__).resolve().parent.parent / "somv2v" / "data" / "scar_bench.json"
    try:
        gmac = float(json.loads(table.read_text())["rows"][variant]["gmac_per_link"])
    except (OSError, KeyError, TypeError, ValueError):
        return None
    # the table counts the variant on the paper's 3 input maps; a model fed more layers has a wider first conv
    # (3 x 3, to max(4, 64 / width_div) channels, on the grid: somv2v/scar/segnet.py, VGG's first stage), which
    # the floor left out (5 % of the shipped model's MACs: a measurement review). No torch here: counted by hand.
    try:
        cin, grid, div = int(cfg.get("in_channels", 3)), int(cfg.get("grid", 80)), int(cfg.get("width_div", 1))
    except (TypeError, ValueError, AttributeError):
        return gmac
    return gmac + max(0, cin - 3) * grid * grid * 9 * max(4, 64 // div) / 1e9


def _frame_sizes(bag, links, scenario, frames: int = 5):
    """Median per frame: prepared points visited by the features, scan bytes, and the pairs."""
    import collections

    import msgs
    from nodes.scar import FramePipeline
    from .bag import iter_bag
    vehicles = sorted({v for l in links for v in l.split("-", 1)})
    topics = [f"/{v}/lidar" for v in vehicles]
    by_stamp = collections.defaultdict(dict)
    nbytes = collections.defaultdict(int)
    for m in iter_bag(bag, topics):
        s = msgs.decode(m.payload)
        by_stamp[s.header.stamp_ns][s.vehicle] = s
        nbytes[s.header.stamp_ns] += len(m.payload)
        if len(by_stamp) > frames:
            break
    pairs = sorted({tuple(sorted(l.split("-", 1))) for l in links})
    pipe = FramePipeline([], None, threads=1)
    visits, sizes = [], []
    for stamp in sorted(by_stamp)[:frames]:
        scans = by_stamp[stamp]
        clouds = {v: pipe.world_points(s) for v, s in scans.items()}
        visits.append(sum(clouds[a].x.size + clouds[b].x.size for a, b in pairs
                          if a in clouds and b in clouds))
        sizes.append(nbytes[stamp])
    return float(np.median(visits)), float(np.median(sizes)), len(pairs)


def stage_floors(bag, links, scenario, model, peak: dict, scar_workers: int, channel_workers: int) -> dict:
    """Floor (ms) of each stage of the bench table, in that table's units."""
    visits, scan_bytes, pairs = _frame_sizes(bag, links, scenario)
    per_core = peak["gflops"] / peak["cores"] * 1e9    # flop/s of one core
    all_cores = peak["gflops"] * 1e9
    bw = peak["copy_gbs"] * 1e9
    ms = 1e3
    out = {"scar.wait": 2 * scan_bytes / bw * ms,
           "scar.features": visits / pairs * FLOPS_PER_POINT / per_core * ms,
           # all pairs on all cores, but never less than one pair on one core (a frame of one pair is that pair)
           "scar.feat_frame": max(visits * FLOPS_PER_POINT / all_cores, visits / pairs * FLOPS_PER_POINT / per_core) * ms}
    gmac = gmac_per_link(model)
    if gmac is not None:
        out["scar.infer"] = 2 * gmac * 1e9 * pairs / all_cores * ms
        out["scar.total"] = out["scar.feat_frame"] + out["scar.infer"]
    paths = 10.0                                          # paths of a live link (2 + a few scatterers)
    map_bytes = 3 * 80 * 80 * 4 + 2000                    # a ScattererMap with its feature maps
    state_bytes = paths * 20 + 1500
    per_worker = -(-len(links) // channel_workers)
    out["channel.model"] = per_worker * paths * FLOPS_PER_PATH / per_core * ms   # the worker's batch
    out["channel.wait"] = 2 * map_bytes / bw * ms
    out["delivery"] = 2 * state_bytes / bw * ms
    # the last message of a burst waits for the ones before it: each copied into its message, then into the socket
    out["scar.publish"] = -(-len(links) // scar_workers) * 2 * map_bytes / bw * ms
    out["channel.publish"] = per_worker * 2 * state_bytes / bw * ms
    if "scar.total" in out:
        out["end_to_end"] = (out["scar.wait"] + out["scar.total"] + out["scar.publish"] + out["channel.wait"]
                             + out["channel.model"] + out["channel.publish"] + out["delivery"])
    return out
