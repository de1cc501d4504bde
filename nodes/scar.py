"""scar node: LidarScans -> one ScattererMap per link (/links/<tx>-<rx>/density).

Pairs the Tx and Rx scans of each link by stamp; when every vehicle of a frame has
arrived (or frame_timeout_ms after the first one) it extracts the features of every
complete link and runs ONE batched ONNX Runtime inference for all of them.
Parameters: scenario (null = shipped), links ("all" or a list of link names), model
(null = shipped), frame_timeout_ms (60), prefilter (true), reuse_reverse (true),
infer_threads (2; ONNX Runtime intra-op threads, never spinning), feature_threads (2).
Sensor topics keep only the newest scan: if the node falls behind it skips frames
(counted as dropped in `somv2v topic list`) instead of queueing them.
"""
from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import msgs

from runtime.params import check_known, get
from runtime.transport import Node

log = logging.getLogger("scar")
KNOWN = {"scenario", "links", "model", "frame_timeout_ms", "prefilter", "reuse_reverse", "infer_threads",
         "feature_threads"}


def select_links(scenario, links):
    """[(name, tx, rx)] from the scenario's links: "all" or a list of names."""
    from somv2v.errors import SomError
    all_links = [(ln.name, ln.tx, ln.rx) for ln in scenario.links]
    if links == "all":
        return all_links
    by_name = {l[0]: l for l in all_links}
    if not isinstance(links, list) or not links:
        raise SomError(f"links {links!r}: should be all or a non-empty list of link names")
    unknown = [l for l in links if l not in by_name]
    if unknown:
        raise SomError(f"links {unknown} are not in {scenario.path} (have {', '.join(by_name)})")
    return [by_name[l] for l in links]


class FramePipeline:
    """Pure: the scans of one frame -> ScattererMaps of its links (features + batched inference)."""

    def __init__(self, links, model, feature_config=None, prefilter=True, reuse_reverse=True, threads=1):
        from somv2v.scar.features import FeatureConfig
        self.links, self.model = links, model
        # numpy releases the GIL in its loops: two threads put both cores on a frame's links while the
        # channel processes wait for it
        self.pool = ThreadPoolExecutor(threads, thread_name_prefix="features") if threads > 1 else None
        self.cfg = feature_config or FeatureConfig()
        self.prefilter = prefilter
        # Tx->Rx and Rx->Tx merge the same two clouds with swapped foci: the ellipsoid, box and maps are the
        # same, so compute (and infer) each unordered pair once. Checked on the first frame (check_symmetry).
        self.reuse_reverse = reuse_reverse
        self.symmetry_checked = False

    def _features(self, world, scans, tx, rx):
        from somv2v.scar.features import extract_features
        # the extra input layers the model was trained with (ONNX metadata), by the same code as training
        return extract_features(world[tx], world[rx], scans[tx].pose[:3], scans[rx].pose[:3], self.cfg,
                                layers=getattr(self.model, "layers", ()))

    def check_symmetry(self, world, scans) -> bool:
        """True if features(A, B) == features(B, A) on this frame; else reuse is switched off."""
        for _, tx, rx in self.links:
            if tx in scans and rx in scans:
                a, b = self._features(world, scans, tx, rx), self._features(world, scans, rx, tx)
                same = np.array_equal(a.maps, b.maps) and np.array_equal(a.box, b.box)
                if not same:
                    log.warning("features of %s-%s and %s-%s differ: computing both directions", tx, rx, rx, tx)
                    self.reuse_reverse = False
                self.symmetry_checked = True
                return same
        return False

    def world_points(self, scan: msgs.LidarScan) -> np.ndarray:
        from somv2v.world.lidar import sensor_to_world
        pts = sensor_to_world(scan.points, scan.pose)
        if self.prefilter:
            # the ground / height filter of extract_features, once per vehicle instead of once per link
            # (idempotent: extract_features applies it again to what is left)
            from somv2v.scar.features import height_filter
            pts = height_filter(pts, self.cfg)
        return pts

    def run(self, scans: dict, stamp_ns: int) -> list:
        t0 = time.perf_counter()
        world = {v: self.world_points(s) for v, s in scans.items()}
        if self.reuse_reverse and not self.symmetry_checked:
            self.check_symmetry(world, scans)
        unique: dict[tuple, int] = {}   # pair key -> index into feats
        jobs, done = [], []
        for name, tx, rx in self.links:
            if tx in scans and rx in scans:
                key = tuple(sorted((tx, rx))) if self.reuse_reverse else (tx, rx)
                if key not in unique:
                    unique[key] = len(jobs)
                    jobs.append((tx, rx))
                done.append((name, tx, rx, unique[key]))
        if self.pool is not None and len(jobs) > 1:
            feats = list(self.pool.map(lambda j: self._features(world, scans, *j), jobs))
        else:
            feats = [self._features(world, scans, *j) for j in jobs]
        t1 = time.perf_counter()
        if not done:
            return []
        dens = self.model.predict(np.stack([f.maps for f in feats]), np.stack([f.box for f in feats]))
        t2 = time.perf_counter()
        out = []
        for name, tx, rx, i in done:
            f, d = feats[i], dens[i]
            st, sr = scans[tx], scans[rx]
            out.append(msgs.ScattererMap(
                msgs.Header(stamp_ns, st.header.seq, "world", 0), name, tx, rx, d, f.box, f.maps[:3], int(f.n_valid),
                st.pose, sr.pose, st.velocity, sr.velocity,
                sources=[msgs.Source(tx, st.header.stamp_ns, st.header.seq, st.header.pub_time_ns),
                         msgs.Source(rx, sr.header.stamp_ns, sr.header.seq, sr.header.pub_time_ns)],
                timings_ms={"scar.features": (t1 - t0) * 1e3 / len(feats), "scar.features_frame": (t1 - t0) * 1e3,
                            "scar.infer_batch": (t2 - t1) * 1e3, "scar.batch_size": float(len(feats))}))
        return out


class FrameAssembler:
    """Pure: collects scans by stamp; says when a frame is ready (all vehicles, or timed out)."""

    def __init__(self, vehicles, timeout_s):
        self.vehicles, self.timeout_s = set(vehicles), timeout_s
        self.frames: dict[int, dict] = {}   # stamp -> {vehicle: scan}
        self.first_seen: dict[int, float] = {}
        self.last_done = -1

    def add(self, scan: msgs.LidarScan, now: float) -> None:
        stamp = scan.header.stamp_ns
        if stamp <= self.last_done or scan.vehicle not in self.vehicles:
            return
        self.frames.setdefault(stamp, {})[scan.vehicle] = scan
        self.first_seen.setdefault(stamp, now)

    def ready(self, now: float):
        """(stamp, scans) of the newest frame that is complete or timed out; older frames are discarded."""
        for stamp in sorted(self.frames, reverse=True):
            scans = self.frames[stamp]
            if len(scans) == len(self.vehicles) or now - self.first_seen[stamp] >= self.timeout_s:
                for s in [s for s in self.frames if s <= stamp]:
                    del self.frames[s]
                    del self.first_seen[s]
                self.last_done = stamp
                return stamp, scans
        return None

    def next_deadline(self):
        return min(self.first_seen.values()) + self.timeout_s if self.first_seen else None


def fake_scans(vehicles, n_points=2000, seed=0) -> dict:
    """Plausible scans (cars 15 m apart on a line, points around them) for warm-up and checks."""
    rng = np.random.default_rng(seed)
    out = {}
    for i, v in enumerate(vehicles):
        pts = np.c_[rng.uniform(-40, 40, n_points), rng.uniform(-10, 10, n_points), rng.uniform(-1.5, 4, n_points)]
        out[v] = msgs.LidarScan(msgs.Header(0, 0, v, 0), v, 0, np.array([15.0 * i, 0.0, 1.8, 0.0]),
                                np.array([10.0, 0.0, 0.0]), pts.astype(np.float32))
    return out


def warm_up(pipe: FramePipeline, vehicles) -> None:
    """Run the whole frame once before data arrives: the first call pays imports, allocations and
    ONNX Runtime's first-run setup (hundreds of ms), which would otherwise hit the first real frames."""
    scans = fake_scans(vehicles)
    pipe.check_symmetry({v: pipe.world_points(s) for v, s in scans.items()}, scans)
    pipe.run(scans, 0)
    pipe.run(scans, 0)


def main(params, remaps, name, should_stop):
    from somv2v.world.scenario import load_scenario

    from .scar_model import load_model
    check_known(params, KNOWN, name)
    scenario = load_scenario(get(params, "scenario", None, str, name))
    links = select_links(scenario, get(params, "links", "all", (str, list), name))
    model = load_model(get(params, "model", None, str, name), get(params, "infer_threads", 2, int, name))
    pipe = FramePipeline(links, model, prefilter=get(params, "prefilter", True, bool, name),
                         reuse_reverse=get(params, "reuse_reverse", True, bool, name),
                         threads=get(params, "feature_threads", 2, int, name))
    vehicles = sorted({v for _, tx, rx in links for v in (tx, rx)})
    asm = FrameAssembler(vehicles, get(params, "frame_timeout_ms", 60.0, float, name) / 1e3)
    node = Node(name, remaps)
    pubs = {l[0]: node.advertise(f"/links/{l[0]}/density", "ScattererMap") for l in links}
    for v in vehicles:
        node.subscribe(f"/{v}/lidar", "LidarScan", latest=True)
    warm_up(pipe, vehicles)
    log.info("%d links, %d vehicles, model %s", len(links), len(vehicles), getattr(model, "path", "?"))
    try:
        while not should_stop():
            deadline = asm.next_deadline()
            wait = 0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic()))
            for topic, scan, recv_ns in node.poll(wait):
                asm.add(scan, time.monotonic())
            frame = asm.ready(time.monotonic())
            if frame is None:
                continue
            stamp, scans = frame
            start_ns = time.time_ns()
            maps = pipe.run(scans, stamp)
            total_ms = (time.time_ns() - start_ns) / 1e6
            for m in maps:
                first_pub = min(s.pub_time_ns for s in m.sources)
                m.timings_ms["scar.wait"] = (start_ns - first_pub) / 1e6  # transport + pairing
                m.timings_ms["scar.total"] = total_ms
                pubs[m.link].publish(m)
    finally:
        node.close()
