"""scar node: LidarScans -> one ScattererMap per link (/links/<tx>-<rx>/density).

Pairs the Tx and Rx scans of each link by stamp; when every vehicle of a frame has
arrived (or frame_timeout_ms after the first one) it extracts the features of every
complete link and infers them batched on ONNX Runtime: by default each of the two feature
threads takes every other pair through features and then one batched call (``infer_split``);
with infer_split false, one batched call for all of them after the features. With ``balance`` (the
default) the threads take the pairs from one queue, longest first, instead of every other pair.
Parameters: scenario (null = shipped), links ("all" or a list of link names), model
(null = shipped), frame_timeout_ms (60), prefilter (true), reuse_reverse (true),
feature_threads (2), infer_split (true: each feature thread infers its own pairs as soon as their
features are done, instead of one batched call after all of them), infer_threads (ONNX Runtime
intra-op threads, never spinning; default 1 with infer_split, else 2; 0 = ONNX Runtime's own default),
pin_threads (auto; true: feature thread k stays on the k-th CPU of the process; auto: true where the
process may use no more CPUs than it has feature threads, as on the project's 2-core machine. Unpinned, after the idle gap
between frames the scheduler kept both threads on one CPU: a frame of 18 links took 19 ms there
against 11-12 pinned, `benchmarks/bench_scar_split.py`; with more CPUs than threads they are left
to the scheduler. docs/streaming.md, fifteenth session),
balance (true: with infer_split, the feature threads take the pairs from one queue, longest first by
their time in the previous frame; false: every n-th pair, as before the eighteenth session),
max_ahead_s (1.0: a scan stamped further ahead of the other vehicles' is rejected),
sync_tolerance_ms (25: scans of different vehicles whose stamps are this close form one frame, keyed by the
earliest; 0 = equal stamps only; keep it under half the sensors' period),
align ("streets": the maps are computed on a grid turned to the streets' direction, estimated from the facades
the LiDARs see, as ScaR was trained on streets along its grid; the maps' header.frame_id then names that frame,
msgs/frames.py; it stays "world" on axis-aligned worlds. "off": always the world frame. A number: that fixed
yaw in degrees, e.g. from a map. somv2v/scar/street_frame.py).
Scans with an implausible stamp, non-finite or out-of-range content, or a vehicle that does
not match their topic are rejected (counted per node, `somv2v topic list`); a confirmed jump
back in time (restarted source, looped bag) resets the frame assembly (somv2v/input_guard.py).
Sensor topics keep only the newest scan: if the node falls behind it skips frames
(counted as dropped in `somv2v topic list`) instead of queueing them.
"""
from __future__ import annotations

import bisect
import collections
import itertools
import logging
import threading
import time
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import msgs

from runtime.log_limit import ReasonLog, StaleRun
from runtime.params import check_known, check_only, get, params_checked
from runtime.transport import Node

log = logging.getLogger("scar")
KNOWN = {"scenario", "links", "model", "frame_timeout_ms", "prefilter", "reuse_reverse", "infer_threads",
         "feature_threads", "infer_split", "pin_threads", "max_ahead_s", "balance", "sync_tolerance_ms", "align"}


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
    twice = sorted({l for l in links if links.count(l) > 1})
    if twice:   # `somv2v run scar links:=[A-B,A-B]` published each map twice a frame (a launch review)
        raise SomError(f"links: {', '.join(twice)}: a link is listed twice")
    return [by_name[l] for l in links]


def resolve_pin_threads(value, threads: int, cpus: int | None = None) -> bool:
    """The pin_threads parameter as a bool: "auto" pins where the process may use no more CPUs than it
    has feature threads (each thread then has a CPU of its own, and a frame needs them all)."""
    import os
    if value != "auto":
        return bool(value)
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return threads > 1 and cpus <= threads


def _pin_to_next_cpu(counter) -> None:
    """Pin the calling thread (Linux affinity is per thread) to the next of the process's CPUs."""
    import os
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[next(counter) % len(cpus)]})


class FramePipeline:
    """Pure: the scans of one frame -> ScattererMaps of its links (features + batched inference)."""

    def __init__(self, links, model, feature_config=None, prefilter=True, reuse_reverse=True, threads=1,
                 split_infer=False, pin_threads=False, balance=True, align="streets"):
        from somv2v.scar.features import FeatureConfig
        from somv2v.scar.street_frame import parse_align
        self.links, self.model = links, model
        # each pair's maps are computed in the world turned so that the streets its two LiDARs see run along the
        # grid, as in ScaR's training (somv2v/scar/street_frame.py; the world frame on axis-aligned worlds). Per
        # pair, from its own two clouds: a sharded graph (each worker seeing other vehicles) computes the same maps
        self.align = parse_align(align)
        self.frames: dict[tuple, object] = {}   # pair key -> StreetFrame
        self.deferred = None                    # (world clouds, poses, [(frame, tx, rx)]): for finish_frame
        self.told_frame = False
        # split_infer: each feature thread runs its own share of the pairs to the end (features, then
        # their inference in the same thread, ONNX Runtime releasing the GIL), so one thread's inference
        # overlaps the other's features and no ONNX Runtime worker has to be woken for the frame
        self.split_infer = split_infer and threads > 1
        # balance (with split_infer): the threads take the pairs from one queue, longest first by the
        # pair's feature time in the previous frame, instead of every n-th pair; each pair's seconds
        self.balance = balance
        self.pair_seconds: dict[tuple, float] = {}
        # the feature kernel runs with the GIL released (somv2v/scar/features_kernel.py): two threads put
        # both cores on a frame's pairs while the channel processes wait for them
        self.threads = threads
        # pin_threads: feature thread k stays on the k-th CPU this process may use (issue 13: after the
        # idle gap between frames the two threads were found on one CPU; the node pins them where it
        # has no more CPUs than threads, resolve_pin_threads)
        self.pool = (ThreadPoolExecutor(threads, thread_name_prefix="features",
                                        initializer=_pin_to_next_cpu if pin_threads else None,
                                        initargs=(itertools.count(),) if pin_threads else ())
                     if threads > 1 else None)
        self.cfg = feature_config or FeatureConfig()
        self.prefilter = prefilter
        # Tx->Rx and Rx->Tx merge the same two clouds with swapped foci: the ellipsoid, box and maps are the
        # same, so compute (and infer) each unordered pair once. Checked on the first frame (check_symmetry).
        self.reuse_reverse = reuse_reverse
        self.symmetry_checked = False

    def frame_of(self, tx, rx):
        """The StreetFrame of the pair (tx, rx) (both directions share it: the same two clouds)."""
        from somv2v.scar.street_frame import StreetFrame
        key = tuple(sorted((tx, rx)))
        fr = self.frames.get(key)
        if fr is None:
            # re-estimated every EVERY_FRAMES frames, the pairs in turn (one pair's ~2 ms on a frame, not all at once);
            # the turn from the pair's names alone, so a sharded worker re-estimates a pair on the frames one worker
            # would (it had been the pair's place among the worker's own pairs: a review)
            fr = self.frames[key] = StreetFrame(self.align, phase=zlib.crc32("|".join(key).encode()))
        return fr

    def reset_frames(self) -> None:
        """Forget every pair's street frame (a time jump: a restarted source or a new bag may be another world)."""
        self.frames.clear()
        self.deferred, self.told_frame = None, False

    def update_frames(self, world, scans, jobs) -> None:
        """Keep this frame's due street-frame estimates for ``finish_frame``: they run after the frame's maps are
        out and take effect from the next frame (issue 13: ~2 ms a pair, never on a frame's critical path; a pair's
        first estimate too, so a turned world's first frame is in the world frame)."""
        self.finish_frame()   # what the last frame left, if no one called it
        due = []
        for tx, rx in dict.fromkeys(tuple(sorted(j)) for j in jobs):   # each pair once (reuse_reverse off)
            fr = self.frame_of(tx, rx)
            if fr.due():
                due.append((fr, tx, rx))
        self.deferred = (world, {v: s.pose for v, s in scans.items()}, due) if due else None

    def finish_frame(self) -> None:
        """Run the re-estimates the last frame left (the node calls this once its maps are published)."""
        if self.deferred is not None:
            world, poses, due = self.deferred
            self.deferred = None
            for fr, tx, rx in due:
                self._estimate(fr, world, poses, tx, rx)

    def _estimate(self, fr, world, poses, tx, rx) -> None:
        from somv2v.scar.street_frame import MAX_TURN_M
        if max(abs(float(poses[v][i])) for v in (tx, rx) for i in (0, 1)) > MAX_TURN_M:
            # turned about the world origin, a coordinate grows by up to sqrt(2): beyond MAX_TURN_M the pair's poses
            # and box could pass the maps' 10 km limit (a review); scar has already said to move the origin
            return
        if fr.update((world[tx], world[rx])) and not self.told_frame:
            self.told_frame = True
            log.info("%s-%s: the streets run at %.3f degrees: its maps in frame %s (each pair's maps are in the "
                     "frame of its own streets, msgs/frames.py)", tx, rx, fr.yaw_deg, fr.frame_id)

    def _features(self, world, scans, tx, rx):
        from somv2v.scar.features import link_features
        fr = self.frame_of(tx, rx)
        a, b = fr.cloud(world[tx]), fr.cloud(world[rx])
        # the extra input layers the model was trained with (ONNX metadata), by the same code as training
        return link_features(a, b, fr.pose(scans[tx].pose)[:3], fr.pose(scans[rx].pose)[:3], self.cfg,
                             layers=getattr(self.model, "layers", ()), keep_points=False)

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

    def world_points(self, scan: msgs.LidarScan):
        """The scan as a VehicleCloud: world frame, ground- and height-filtered, once per vehicle and frame."""
        from somv2v.scar.features import VehicleCloud
        if not self.prefilter:
            from somv2v.world.lidar import sensor_to_world
            return VehicleCloud(sensor_to_world(scan.points, scan.pose), self.cfg)
        return VehicleCloud.from_scan(scan.points, scan.pose, self.cfg)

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
        if not done:
            return []
        if self.align == "streets":
            self.update_frames(world, scans, jobs)
        if self.split_infer and len(jobs) > 1:
            feats, dens, t1 = (self._balanced if self.balance else self._split)(world, scans, jobs)
        else:
            if self.pool is not None and len(jobs) > 1:
                feats = list(self.pool.map(lambda j: self._features(world, scans, *j), jobs))
            else:
                feats = [self._features(world, scans, *j) for j in jobs]
            t1 = time.perf_counter()
            dens = self.model.predict(np.stack([f.maps for f in feats]), np.stack([f.box for f in feats]))
        t2 = time.perf_counter()
        out = []
        for name, tx, rx, i in done:
            f, d = feats[i], dens[i]
            st, sr = scans[tx], scans[rx]
            fr = self.frame_of(tx, rx)   # the whole map in the pair's frame (its header says which)
            out.append(msgs.ScattererMap(
                msgs.Header(stamp_ns, st.header.seq, fr.frame_id, 0), name, tx, rx, d, f.box, f.maps[:3],
                int(f.n_valid), fr.pose(st.pose), fr.pose(sr.pose), fr.vector(st.velocity), fr.vector(sr.velocity),
                sources=[msgs.Source(tx, st.header.stamp_ns, st.header.seq, st.header.pub_time_ns),
                         msgs.Source(rx, sr.header.stamp_ns, sr.header.seq, sr.header.pub_time_ns)],
                timings_ms={"scar.features": (t1 - t0) * 1e3 / len(feats), "scar.features_frame": (t1 - t0) * 1e3,
                            "scar.infer_batch": (t2 - t1) * 1e3, "scar.batch_size": float(len(feats))}))
        return out

    def _split(self, world, scans, jobs):
        """(features, densities, the time the last feature map was done) with every pool thread taking
        every n-th pair through features and inference. The densities equal the one batched call's (the
        network treats each map of a batch on its own). With split inference, scar.infer_batch is what
        inference adds after the last feature map, not the whole inference time.

        Pairs that do not share evenly (9 pairs on 2 threads: 5 and 4) leave a thread idle while another
        infers its extra row; so a thread with one pair more hands its last map to a thread with one
        less, which infers it after its own rows (issue 13: the frame ends ~0.6 ms sooner)."""
        n = min(self.threads, len(jobs))
        q, r = divmod(len(jobs), n)
        # the last job of thread i < r is inferred by thread r + i where there is one (else by thread i)
        handed = {i: r + i for i in range(r) if r + i < n}
        feats, dens = [None] * len(jobs), [None] * len(jobs)
        ready = {i: threading.Event() for i in handed}

        def infer(idx):
            self._infer_rows(feats, dens, idx)

        def share(k):
            mine = list(range(k, len(jobs), n))
            try:
                for j in mine:
                    feats[j] = self._features(world, scans, *jobs[j])
            finally:   # a failed map must not leave its taker waiting (it fails on the missing map instead)
                if k in ready:
                    ready[k].set()
            t = time.perf_counter()
            infer(mine[:-1] if k in handed else mine)
            for i, taker in handed.items():
                if taker == k:
                    ready[i].wait()
                    infer([i + n * q])   # thread i's last job
            return t

        done = list(self.pool.map(share, range(n)))
        return feats, np.stack(dens), max(done)

    def _infer_rows(self, feats, dens, idx) -> None:
        """dens[j] for every j in idx: one batched call on their feature maps (the rows a thread made)."""
        ds = self.model.predict(np.stack([feats[j].maps for j in idx]), np.stack([feats[j].box for j in idx]))
        for j, d in zip(idx, ds):
            dens[j] = d

    def _balanced(self, world, scans, jobs):
        """``_split``'s result with the pairs shared by cost: every thread takes the next pair from one
        queue, ordered longest first by the pair's feature time in the previous frame (a pair not timed
        yet first, in link order), then infers the rows it made in one call.

        Why (issue 13): a frame's pairs differ in cost (more points in the VR, more bounces), and every
        n-th pair to each thread left one thread idle while the other finished (in one in-process run,
        13.0 against 15.8 ms of a median frame's work), so the frame waited for the slower thread.
        Longest first keeps the last pairs short, so the threads' features end within one short pair.
        (Each row inferred on its own as soon as its features were done balanced the inference too,
        but cost 1.07x the frame: a row alone takes 0.74 ms against 0.68 in a batch, and the features
        between the rows evict the network's weights.) The densities are the batched call's (the
        network treats each map of a batch on its own)."""
        n = min(self.threads, len(jobs))
        cost = self.pair_seconds
        order = sorted(range(len(jobs)), key=lambda j: -cost.get(jobs[j], float("inf")))
        queue = iter(order)
        lock = threading.Lock()
        feats, dens = [None] * len(jobs), [None] * len(jobs)

        def share(_):
            mine = []
            while True:
                with lock:
                    j = next(queue, None)
                if j is None:
                    break
                t = time.perf_counter()
                feats[j] = self._features(world, scans, *jobs[j])
                cost[jobs[j]] = time.perf_counter() - t
                mine.append(j)
            t = time.perf_counter()
            if mine:
                self._infer_rows(feats, dens, mine)
            return t

        done = list(self.pool.map(share, range(n)))
        return feats, np.stack(dens), max(done)


SYNC_TOLERANCE_S = 0.025   # scans of different vehicles this close in stamp form one frame (sync_tolerance_ms)


def pair_frames(scans, tolerance_s: float = SYNC_TOLERANCE_S) -> dict:
    """{stamp: {vehicle: scan}}: the frames FrameAssembler forms, for scans that are all there at once (offline):
    they are put into one in stamp order (no stamp guard, nothing processed), by its own rule (_frame_of)."""
    asm = FrameAssembler((), 0.0, sync_tolerance_s=tolerance_s)
    for s in sorted(scans, key=lambda s: s.header.stamp_ns):
        asm._put(s, 0.0)
    return asm.frames


class FrameAssembler:
    """Pure: collects scans by stamp; says when a frame is ready (all vehicles, or timed out).

    Every stamp goes through a StampGuard first: a stamp far ahead of the other vehicles' is
    rejected (it must not make every later scan look "late"), and a confirmed jump back (a
    restarted simulator, a looped or new bag) empties the assembler and starts afresh."""

    def __init__(self, vehicles, timeout_s, guard=None, links=None, sync_tolerance_s: float = None):
        from somv2v.input_guard import StampGuard
        self.vehicles, self.timeout_s = set(vehicles), timeout_s
        # scans of different vehicles whose stamps are this close belong to one frame (ROS message_filters'
        # ApproximateTime): only exactly equal stamps paired, so two free-running sensors published as the docs
        # said (each stamping its own sweep) never formed a frame, and no one said why (a client review, 31st
        # session: sensors 7 ms apart, 0 ChannelStates). Below half the sensors' period.
        self.tolerance_ns = int(round((SYNC_TOLERANCE_S if sync_tolerance_s is None else sync_tolerance_s) * 1e9))
        self.guard = guard or StampGuard()
        # the (tx, rx) pairs a frame can form; None: any two vehicles
        self.pairs = None if links is None else [(tx, rx) for _, tx, rx in links]
        self.frames: dict[int, dict] = {}   # stamp -> {vehicle: scan}
        self.first_seen: dict[int, float] = {}
        self._keys: list[int] = []          # the frames' stamps, sorted (_frame_of looks only near a stamp)
        self.last_done = -1
        self.last_done_vehicles: frozenset = frozenset()
        self.unlinked = 0   # timed-out frames that formed no link, dropped on their own
        # per vehicle, the run of frames that timed out holding its scan alone, not ended by a frame of it that was
        # processed: [clock time of the first, frames] (tell_unpaired)
        self.alone_run: dict[str, list] = {}
        self.late = 0       # scans of a frame already processed (or passed over), dropped
        self.stale = 0      # frames that waited longer than STALE_S for their turn (a stopped node), dropped
        self.heard_at: dict[str, float] = {}   # vehicle -> clock time of its last scan taken
        self.created: float | None = None       # clock time of the first scan taken
        # the frames closed lately (processed, passed over or dropped unlinked): stamp -> (clock time the frame was
        # first seen, its vehicles), so that a scan arriving after its frame closed is known for what it is
        self.closed: dict[int, tuple] = {}
        # per vehicle, the run of its scans that came after their frame had closed, past frame_timeout: [clock time
        # of the first, scans, last delay (s)] (tell_unpaired says it once: raise frame_timeout_ms)
        self.late_run: dict[str, list] = {}
        self._pending = False   # ready() returned an older frame while a newer one is ready: no wait before it
        self.told_late: set = set()   # the vehicles tell_unpaired has said are late on delivery

    # A vehicle not heard this long while the node runs is absent: frames stop waiting for it. A vehicle that is
    # never published (a scenario whose names differ from the sensors', a dead driver) held every frame for the
    # whole frame_timeout (60 ms), so the other links ran at twice their latency, and no one said why (a probe
    # of other layouts, 21st session).
    ABSENT_S = 3.0
    ACTIVE_S = 1.0   # ... while another vehicle was heard this recently (no absence at the end of a bag)
    STALE_S = 1.0    # a frame held this long (far past frame_timeout) was held by a stopped node: dropped

    def absent(self, now: float) -> set:
        """The vehicles not heard for ABSENT_S while another is (none in the first ABSENT_S after the first scan,
        and none when every vehicle has gone quiet, as at the end of a bag: review)."""
        if self.created is None or now - self.created < self.ABSENT_S:
            return set()
        if not self.heard_at or now - max(self.heard_at.values()) > self.ACTIVE_S:
            return set()
        return {v for v in self.vehicles if now - self.heard_at.get(v, self.created) >= self.ABSENT_S}

    def reset(self) -> None:
        self.frames.clear()
        self.first_seen.clear()
        self._keys.clear()
        self.last_done = -1
        self.last_done_vehicles = frozenset()
        self.alone_run.clear()
        self.closed.clear()
        self.late_run.clear()
        self._pending = False

    def _open(self, stamp: int, first_seen: float, members: dict | None = None) -> None:
        self.frames[stamp] = {} if members is None else members
        self.first_seen[stamp] = first_seen
        bisect.insort(self._keys, stamp)

    CLOSED_KEPT = 64   # frames remembered after they close (late_of)

    def _close(self, stamp: int) -> dict:
        seen = self.first_seen.pop(stamp)
        del self._keys[bisect.bisect_left(self._keys, stamp)]
        scans = self.frames.pop(stamp)
        self.closed[stamp] = (seen, frozenset(scans))
        while len(self.closed) > self.CLOSED_KEPT:
            del self.closed[next(iter(self.closed))]
        return scans

    def _late_of(self, scan, now: float) -> None:
        """A scan whose frame has closed without its vehicle: how long after the frame was first seen it came
        (its delivery delay past frame_timeout). A vehicle whose scans come 75 ms after the others' got no map,
        and scar said nothing, or blamed the clocks (a timing review): recorded for tell_unpaired."""
        stamp, tol = scan.header.stamp_ns, self.tolerance_ns
        for key, (seen, members) in self.closed.items():
            if abs(key - stamp) <= tol and scan.vehicle not in members:
                run = self.late_run.setdefault(scan.vehicle, [now, 0, 0.0])
                run[1] += 1
                run[2] = now - seen
                return

    def add(self, scan: msgs.LidarScan, now: float):
        """Take one scan; returns the guard's Verdict (OK, REJECT, or JUMP after which the assembler was reset)."""
        from somv2v.input_guard import JUMP, OK, REJECT, Verdict
        if scan.vehicle not in self.vehicles:
            return Verdict(REJECT, f"vehicle {scan.vehicle!r} is not one of this node's")
        v = self.guard.check(scan.vehicle, scan.header.stamp_ns, scan, scan.header.pub_time_ns)
        if v.action == REJECT:
            return v
        if v.action == JUMP:
            self.reset()
            for held in v.replay:
                self._put(held, now)
        self._put(scan, now)
        return v

    def _frame_of(self, scan) -> int:
        """The frame a scan joins: the one of its stamp, or the nearest whose every scan is within the tolerance
        of it and lacks its vehicle (keyed, then, by the earliest stamp in it; so a frame spans at most the
        tolerance, whatever the order the scans came in: the re-read of the change found three sensors 20 ms
        apart in one frame or two by their arrival order); else a new one."""
        stamp, tol = scan.header.stamp_ns, self.tolerance_ns
        if stamp in self.frames or not tol:
            return stamp
        best = None
        keys = self._keys[bisect.bisect_left(self._keys, stamp - tol):bisect.bisect_right(self._keys, stamp + tol)]
        for key in keys:
            members = self.frames[key]
            if scan.vehicle not in members and all(abs(m.header.stamp_ns - stamp) <= tol for m in members.values()):
                if best is None or abs(key - stamp) < abs(best - stamp):
                    best = key
        if best is None:
            return stamp
        if stamp < best:   # re-keyed by its earliest stamp, so that a frame's stamp does not hang on arrival order
            seen = self.first_seen[best]
            self._open(stamp, seen, self._close(best))
            best = stamp
        return best

    def _put(self, scan, now) -> None:
        stamp = scan.header.stamp_ns
        # a straggler of a frame already processed: its stamp, or within the tolerance after it for a vehicle the
        # frame lacked (a vehicle it held is sending its next frame: at 40 Hz a sensor's frames are 25 ms apart,
        # and every other one was dropped as late: the re-read of the change)
        late = stamp <= self.last_done or (self.last_done >= 0 and stamp - self.last_done <= self.tolerance_ns
                                           and scan.vehicle not in self.last_done_vehicles)
        if late:
            self._late_of(scan, now)
            self.late += 1
            # ... but its vehicle is there: once absent, frames no longer waited for it, so a vehicle whose scans
            # come a little after the others' stayed absent for good after a drop-out, every scan late (a restart
            # probe, 23rd session: Car1 20 ms behind, silent 5 s, then 0 Hz for the rest of the run)
            self.heard_at[scan.vehicle] = now
            return
        stamp = self._frame_of(scan)
        if stamp not in self.frames:
            self._late_of(scan, now)   # (only a scan that opens a frame may have missed a closed one)
            self._open(stamp, now)
        self.frames[stamp][scan.vehicle] = scan
        self.heard_at[scan.vehicle] = now
        if self.created is None:
            self.created = now

    def _links_any(self, scans) -> bool:
        if self.pairs is None:
            return len(scans) >= 2
        return any(tx in scans and rx in scans for tx, rx in self.pairs)

    def ready(self, now: float):
        """(stamp, scans) of the newest frame that is complete or timed out; older frames are discarded.

        A timed-out frame that forms no link is dropped on its own (counted in ``unlinked``): one vehicle's
        scan stamped ahead of the others (a glitch, a duplicate driver's clock) formed a frame of that vehicle
        alone, and as the newest ready frame it discarded every older one and made the next scans of all
        vehicles stragglers (review, nineteenth session: one such scan 0.5 s ahead blanked all 18 links)."""
        need = len(self.vehicles)
        gone = self.absent(now) if self.frames else ()
        # (and past twice the frame timeout, which may be set longer: review, 23rd session)
        held = max(self.STALE_S, 2 * self.timeout_s)
        for stamp in [s for s in self.frames if now - self.first_seen[s] > held]:
            # held past any timeout: this node was stopped (SIGSTOP, a long stall) with the frame half-built; it
            # would go out seconds old as live (a restart probe, 23rd session), and the fresh scans are here
            self._close(stamp)
            self.stale += 1
            self.last_done = max(self.last_done, stamp)
        for stamp in sorted(self.frames, reverse=True):
            scans = self.frames[stamp]
            # complete: every vehicle that is not absent (an absent one's scan, if it comes back, still counts)
            complete = len(scans) == need or (
                bool(gone) and all(v in scans for v in self.vehicles - gone) and self._links_any(scans))
            timed_out = now - self.first_seen[stamp] >= self.timeout_s
            if not complete and timed_out and not self._links_any(scans):
                self._close(stamp)
                self.unlinked += 1
                if len(scans) == 1:
                    run = self.alone_run.setdefault(next(iter(scans)), [now, 0])
                    run[1] += 1
                continue
            if complete or timed_out:
                # an older frame that forms a link and came within the timeout is processed first: its missing
                # vehicles have moved on to this frame, so it will not complete (two 20 Hz LiDARs beside a 10 Hz
                # one: every other frame of their link was passed over, uncounted, and the link ran at 10 Hz: a
                # timing review). Older ones (a backlog after a slow frame) are passed over, as before.
                older = [s for s in sorted(self.frames) if s < stamp and now - self.first_seen[s] < self.timeout_s
                         and self._links_any(self.frames[s])]
                if older:
                    stamp, scans, self._pending = older[0], self.frames[older[0]], True
                else:
                    self._pending = False
                for s in [s for s in self.frames if s <= stamp]:
                    self._close(s)
                self.last_done = stamp
                self.last_done_vehicles = frozenset(scans)
                for v in scans:
                    self.alone_run.pop(v, None)
                    self.late_run.pop(v, None)
                return stamp, scans
        self._pending = False
        return None

    def next_deadline(self):
        """When ready() should be asked again: now, while a ready frame waits behind one it returned."""
        if self._pending and self.frames:
            return 0.0
        return min(self.first_seen.values()) + self.timeout_s if self.first_seen else None


FAR_M = 1000.0   # a sensor farther from the world origin than this is told about once (float32 layers)
UNPAIRED_S = 2.0   # a vehicle whose every frame timed out alone this long, while it and another are heard, is told


def tell_unpaired(asm: FrameAssembler, told: bool, now: float) -> bool:
    """Say once (True from then on) that a vehicle's frames have all timed out with its scan alone for UNPAIRED_S,
    while it and another vehicle were heard in the last half second: its stamps are not within the tolerance of
    the others'. The count alone, `unlinked_frames`, was all a user publishing two free-running sensors saw (a
    client review, 31st session); a sensor that stopped (its partner then alone) is no longer heard, and is not
    told of (the re-read of the change)."""
    live = {v for v, t in asm.heard_at.items() if now - t <= 0.5}
    # scans that come after their frame closed: a delivery delay past frame_timeout_ms, not a clock (said once a
    # vehicle; before, the vehicle's links got no frame in silence, or the clocks were blamed: a timing review)
    for v, (first, n, delay) in sorted(asm.late_run.items()):
        if v not in asm.told_late and now - first >= UNPAIRED_S and n >= 5 and v in live:
            asm.told_late.add(v)
            log.warning("/%s/lidar: its scans arrive about %.0f ms after the first scan of their frame, past "
                        "frame_timeout_ms = %.0f: they miss their frames (%d lately, counted as `late`) and its links "
                        "get none; raise scar's frame_timeout_ms above that delay (docs/streaming.md, 'Publishing "
                        "from your own process')", v, delay * 1e3, asm.timeout_s * 1e3, n)
    if told:
        return told
    if any(n >= 5 for _, n, _ in asm.late_run.values()):
        return told   # frames alone because a vehicle's scans come late: said above, not the clocks
    who = {v: run for v, run in asm.alone_run.items() if now - run[0] >= UNPAIRED_S and v in live and live - {v}}
    if not who:
        return told
    log.warning("%s: every frame of the last %.0f s or more timed out holding that vehicle's scan alone, while the "
                "others were heard: no other vehicle's scan was stamped within sync_tolerance_ms = %g of it. A frame "
                "pairs the scans whose header.stamp_ns are that close: stamp every vehicle's sweeps on one clock "
                "(docs/streaming.md, 'Publishing from your own process')",
                ", ".join(f"{v} ({run[1]} frames)" for v, run in sorted(who.items())), UNPAIRED_S,
                asm.tolerance_ns / 1e6)
    return True


STALL_MS, STALL_FACTOR = 1000.0, 5.0   # stalled_in_frame: over a second, and 5x the recent median


def stalled_in_frame(total_ms: float, recent_ms) -> bool:
    """A frame's work took over STALL_MS and over STALL_FACTOR x the median of the recent frames: the node was
    stopped in it. A node slow on every frame (a big graph on a slow host) keeps publishing."""
    if total_ms <= STALL_MS:
        return False
    if not recent_ms:
        return False      # nothing to judge by (the first frame after start pays its own setup)
    return total_ms > STALL_FACTOR * sorted(recent_ms)[len(recent_ms) // 2]


class ScanGate:
    """Pure: the node boundary of scar. A scan is used only if its topic, content and stamp are plausible;
    otherwise it is counted as rejected (logged the first times, the first of each kind of reason, then every
    100th: runtime.log_limit). Time jumps are logged once."""

    def __init__(self, asm: FrameAssembler, counters: dict, log_every: int = 100):
        self.asm, self.counters, self.log_every = asm, counters, log_every
        self.reasons = ReasonLog(3, log_every)
        self.stale_run = StaleRun(log, "scans")
        self.last_rejected: dict[str, tuple] = {}   # topic -> (clock time, reason) of its last rejected scan
        self.told_far = False   # said once: a sensor farther than FAR_M from the origin
        self.on_jump = None     # called on a confirmed time jump (the node forgets its street frames: another world?)
        self.counters.setdefault("rejected", 0)
        self.counters.setdefault("time_jumps", 0)

    def _reject(self, topic, why) -> None:
        n = self.counters["rejected"] = self.counters["rejected"] + 1
        if len(self.last_rejected) < 1024 or topic in self.last_rejected:
            self.last_rejected[topic] = (time.monotonic(), why)
        if self.reasons.should_log(n, why):   # the first of each kind of reason too
            log.warning("%s: rejected scan #%d: %s", topic, n, why)

    def why_absent(self, topic: str, within_s: float) -> str:
        """What to say of a vehicle not heard for within_s: its scans may arrive and all be refused (a source
        whose clock restarted while the others' went on); the node said "no scan" (a restart probe, 23rd session)."""
        at, why = self.last_rejected.get(topic, (None, ""))
        if at is not None and time.monotonic() - at <= within_s:
            hint = (" (its clock went back while the others' went on? its scans are used again once they agree "
                    "with the others', or when every source restarts together)" if "behind" in why else "")
            return f"scans on {topic} arrive but none was usable for {within_s:.0f} s; the last: {why}{hint}"
        return f"no scan from {topic} for {within_s:.0f} s while others arrive"

    def offer(self, topic: str, scan: msgs.LidarScan, now: float) -> bool:
        from somv2v.input_guard import JUMP, REJECT, STALE, check_scan
        if topic != f"/{scan.vehicle}/lidar":
            self._reject(topic, f"scan of {scan.vehicle!r} on {topic}")
            return False
        bad = check_scan(scan.points, scan.pose, scan.velocity)
        if bad:
            self._reject(topic, bad)
            return False
        far = max(abs(float(scan.pose[0])), abs(float(scan.pose[1])))
        if not self.told_far and far > FAR_M:
            self.told_far = True
            log.warning("%s: the sensor is %.1f km from the world origin: ScaR's extra layers are computed in float32 "
                        "world coordinates, which lose precision there (a channel review, 31st session: specular2 "
                        "differed by up to 0.18 at 2 km and 0.82 at (9, -9) km from the same scene at the origin): put "
                        "the world's origin near the vehicles (bag import --origin first)", topic, far / 1e3)
        v = self.asm.add(scan, now)
        # the assembler's own drops, shown by `somv2v topic list` beside `rejected`
        self.counters["late"], self.counters["unlinked_frames"] = self.asm.late, self.asm.unlinked
        self.counters["stale_frames"] = self.asm.stale
        if v.action == REJECT:
            if v.reason.startswith(STALE):   # said once for the episode, by stale_run (not a line each)
                self.stale_run.stale(v.queued_s, self.counters)
                return False
            self._reject(topic, f"stamp {scan.header.stamp_ns / 1e9:.3f} s: {v.reason}")
            return False
        self.stale_run.fresh()
        if v.action == JUMP:
            self.counters["time_jumps"] += 1
            direction = "back" if v.jump_ns < 0 else "ahead"
            log.warning("time jumped %s by %.3f s (%s), resetting", direction, abs(v.jump_ns) / 1e9, v.reason)
            if self.on_jump is not None:
                self.on_jump()
        return True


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
    pipe.reset_frames()   # the fake scans' frames are not the streets'


def node_topic_of(remaps: dict, topic: str) -> str:
    """The topic name the node asked for (before a remap): /<vehicle>/lidar."""
    for src, dst in remaps.items():
        if dst == topic:
            return src
    return topic


def main(params, remaps, name, should_stop):
    import numpy.random  # noqa: F401  in this thread first: numba imports it too, and two threads importing it at once can deadlock
    # every parameter is checked before anything starts in the background: a refused one stops the node with
    # no numba thread left loading behind it (in a test process, such a thread held a lock a later fork needed)
    check_known(params, KNOWN, name)
    split = get(params, "infer_split", True, bool, name)
    infer_threads = get(params, "infer_threads", 1 if split else 2, int, name, lo=0, hi=256)
    threads = get(params, "feature_threads", 2, int, name, lo=1, hi=256)
    pin = get(params, "pin_threads", "auto", (bool, str), name)
    if pin not in (True, False, "auto"):
        from runtime.params import ParamError
        raise ParamError(f"{name}: pin_threads {pin!r} should be true, false or auto")
    prefilter = get(params, "prefilter", True, bool, name)
    reuse_reverse = get(params, "reuse_reverse", True, bool, name)
    balance = get(params, "balance", True, bool, name)
    max_ahead = get(params, "max_ahead_s", 1.0, float, name, above=0, hi=3600)
    frame_timeout_s = get(params, "frame_timeout_ms", 60.0, float, name, above=0, hi=60_000) / 1e3
    sync_tolerance_s = get(params, "sync_tolerance_ms", 25.0, float, name, lo=0, hi=1000) / 1e3
    align = get(params, "align", "streets", (str, int, float), name)
    from somv2v.scar.street_frame import parse_align
    try:
        align = parse_align(align)
    except ValueError as exc:
        from runtime.params import ParamError
        raise ParamError(f"{name}: {exc}") from None
    scenario_file = get(params, "scenario", None, str, name)
    links_param = get(params, "links", "all", (str, list), name)
    model_file = get(params, "model", None, str, name)
    from somv2v.world.scenario import load_scenario

    from .scar_model import load_model
    links = select_links(load_scenario(scenario_file), links_param)
    if check_only():   # launch --check: the model file is a parameter too; nothing starts in the background
        load_model(model_file, infer_threads)
        params_checked()
    from somv2v.scar import features_kernel
    # then first thing: numba loads the compiled kernel while the node loads its model (numpy until it is ready)
    features_kernel.warm_up(background=True)
    model = load_model(model_file, infer_threads)
    from somv2v.scar import specular
    if any(x in specular.FUSED_LAYERS for x in getattr(model, "layers", ())):
        # the extra layers' one compiled pass (numpy until it is ready), after the feature kernel in
        # the same thread so that no two threads import numba at once
        specular.warm_up(background=True, after=features_kernel.warm_up)
    from somv2v.scar import street_frame
    if align == "streets":   # the street scores, compiled after the feature kernel (numpy meanwhile)
        street_frame.warm_up(background=True, after=features_kernel.warm_up)
    from somv2v.scar import raylaunch
    if set(raylaunch.RAY_LAYERS) & set(getattr(model, "layers", ())):
        # the ray launch has no fast fallback (its Python twin takes seconds a link): load it before the
        # first frame, after the feature kernel has imported numba (no two first imports at once)
        raylaunch.warm_up(after=features_kernel.warm_up)
    pipe = FramePipeline(links, model, prefilter=prefilter, reuse_reverse=reuse_reverse,
                         threads=threads, split_infer=split, pin_threads=resolve_pin_threads(pin, threads),
                         balance=balance, align=align)
    vehicles = sorted({v for _, tx, rx in links for v in (tx, rx)})
    from somv2v.input_guard import StampGuard, check_density_map
    asm = FrameAssembler(vehicles, frame_timeout_s, StampGuard(max_ahead_s=max_ahead, max_behind_s=max_ahead),
                         links=links, sync_tolerance_s=sync_tolerance_s)
    node = Node(name, remaps)
    gate = ScanGate(asm, node.counters)
    gate.on_jump = pipe.reset_frames   # a restarted source or a new bag may be another world: its streets anew
    pubs = {l[0]: node.advertise(f"/links/{l[0]}/density", "ScattererMap") for l in links}
    for v in vehicles:
        node.subscribe(f"/{v}/lidar", "LidarScan", latest=True)
    warm_up(pipe, vehicles)
    log.info("%d links, %d vehicles, model %s", len(links), len(vehicles), getattr(model, "path", "?"))
    told_absent: set = set()
    recent_ms = collections.deque(maxlen=50)   # the last frames' work (ms): a frame far over them was a stop
    next_absent_check = time.monotonic() + 1.0
    told_alone = False
    try:
        while not should_stop():
            if time.monotonic() >= next_absent_check:   # said once a vehicle, and again when it is back
                next_absent_check = time.monotonic() + 1.0
                gone = asm.absent(time.monotonic())
                for v in sorted(gone - told_absent):
                    log.warning("%s: its links get no maps, and frames no longer wait for it (`somv2v topic list` "
                                "shows what is published)", gate.why_absent(f"/{v}/lidar", asm.ABSENT_S))
                for v in sorted(told_absent - gone):
                    log.info("/%s/lidar is back", v)
                told_absent = gone
                node.counters["absent_vehicles"] = len(gone)
            deadline = asm.next_deadline()
            wait = 0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic()))
            for topic, scan, recv_ns in node.poll(wait):
                gate.offer(node_topic_of(remaps, topic), scan, time.monotonic())
            frame = asm.ready(time.monotonic())
            told_alone = tell_unpaired(asm, told_alone, time.monotonic())
            if frame is None:
                continue
            stamp, scans = frame
            start_ns = time.time_ns()
            maps = pipe.run(scans, stamp)
            total_ms = (time.time_ns() - start_ns) / 1e6
            if stalled_in_frame(total_ms, recent_ms):
                # stopped (SIGSTOP) while it worked on this frame: its maps would go out as live, seconds old (a
                # re-probe, 23rd session: one 15-s-old state a link after the queued scans had been refused)
                asm.stale += 1   # the gate shows asm.stale as `stale_frames` (a node.count here was overwritten)
                node.counters["stale_frames"] = asm.stale
                log.warning("the frame at %.3f s took %.1f s (this node was stopped or starved): not published",
                            stamp / 1e9, total_ms / 1e3)
                continue
            recent_ms.append(total_ms)
            # with reuse_reverse, A->B and B->A carry the same maps with the poses swapped: one check a pair
            passed, ready = set(), []
            for m in maps:
                pair = frozenset((m.tx, m.rx)) if pipe.reuse_reverse else (m.tx, m.rx)
                bad = None if pair in passed else check_density_map(
                    m.density, m.box, m.features, m.tx_pose, m.rx_pose, m.tx_velocity, m.rx_velocity, m.n_valid)
                if not bad:
                    passed.add(pair)
                    ready.append(m)
                elif node.count("withheld") <= 3:   # never publish what the channel model would turn into NaN
                    log.warning("%s: not publishing a density map: %s", m.link, bad)
            # every map checked first, then published back to back: a channel worker gathers a frame's maps
            for m in ready:
                first_pub = min(s.pub_time_ns for s in m.sources)
                m.timings_ms["scar.wait"] = (start_ns - first_pub) / 1e6  # transport + pairing
                m.timings_ms["scar.total"] = total_ms
                # from the end of the frame's work to this map's publication: checks and the maps published before
                m.timings_ms["scar.publish"] = (time.time_ns() - start_ns) / 1e6 - total_ms
                pubs[m.link].publish(m, renumber=True)
            pipe.finish_frame()   # the street frames' re-estimates, after the maps are out (the next frame's)
    finally:
        node.close()
