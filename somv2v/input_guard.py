"""Checks at a node's input boundary: is this stamp plausible, is this content sane? (pure: no transport)

A node on a live bus lives with sensors that restart, clocks that jump and neighbours that
send garbage. Two things decide whether a well-formed message is used:

``StampGuard`` (time). The node's *present* is the lower median of the newest stamps of its live
sources (vehicles or links): a source is live while it keeps its own pace, heard within 2.5 of its
mean arrival intervals (``resync_s`` before it has one; at most 10 s). For each new stamp t
from source s:

- t more than ``max_ahead_s`` ahead of the present (or 1.5 x the clock time since the present's
  source was heard, if that is more: stamps move on as time does, a source slower than 1 Hz),
  or, when stamps are wall-clock times, ahead of the wall clock, is *rejected*, never adopted:
  one scan from another clock must not become "now" for the whole pipeline.
- t before the source's own last stamp, or more than ``max_behind_s`` behind the present, is
  a backward jump candidate. One such stamp alone is rejected (a stale message); a second
  one that agrees with it (within ``max_ahead_s``) confirms a *time jump* (a restarted
  source, a looped or new bag) if the old timeline has also gone quiet: nothing accepted for
  ``jump_quiet_s`` (a few frame periods) and no source live by its own pace. A live stream is
  never thrown away for stale stamps sent beside it, however slow its sensors. The guard
  forgets the old timeline and says so once; the node resets its own state
  and goes on with both messages.
- If no stamp was plausible for ``resync_s`` seconds, and no source is live by its own pace, while
  implausible ones keep arriving, the old timeline is gone (its source stopped): the guard adopts
  the new one (a jump too).
  While the real stream is alive a hostile stamp is therefore never adopted.

Why a median of live sources (review, eighteenth session): the present was the newest stamp of any
source, and one link whose maps each ran 0.9 s ahead of the last (always within ``max_ahead_s``)
walked it away from every other link, whose maps were then all rejected as behind it. No one source
moves the median while the others keep arriving, so such a walk is rejected after its first step and
the others go on. Liveness is judged on each source's own pace, not a fixed second: a source that
stops leaves the median within a few of its intervals, so a stream that goes on alone at a replay
rate of 5x (its stamps 0.5 s a tenth of a second) is not held back by it.

Content (``check_scan``, ``check_density_map``, ``check_channel_state``): non-finite or
out-of-range numbers, degenerate clouds and mislabelled sources are reasons to reject;
empty or sparse clouds are valid.
"""
from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass

import numpy as np

OK, REJECT, JUMP = "ok", "reject", "jump"
WALL_CLOCK_WINDOW_NS = 86_400 * 10**9  # a stamp within a day of time.time_ns() is taken as a wall-clock stamp


@dataclass
class Verdict:
    action: str              # OK, REJECT or JUMP (JUMP: reset your state, then use `replay` + this message)
    reason: str = ""
    jump_ns: int = 0          # JUMP: how far the present moved (negative = back)
    replay: tuple = ()        # JUMP: earlier held messages of the new timeline, oldest first
    queued_s: float = 0.0     # how long the message sat in a queue beyond its source's usual latency (_queued_s)


_NUMBERS = re.compile(r"[-+]?\d[\d.]*")
STALE = "stale"   # the first word of the reason a stale message (queued too long) is refused with


class StampGuard:
    def __init__(self, max_ahead_s: float = 1.0, max_behind_s: float = 1.0, resync_s: float = 1.0,
                 jump_quiet_s: float = 0.25, clock=time.monotonic, wall_ns=time.time_ns, max_queued_s: float = 1.0):
        self.max_ahead = int(max_ahead_s * 1e9)
        # after this node stalled (no check for longer than this), a message that sat longer than this in a queue is
        # stale (_stale): refused, so that a node woken from a stop goes on with the newest data and does not publish
        # seconds-old results as live (a restart probe, 23rd session: a channel worker SIGSTOPped 15 s sent 48-110
        # ChannelStates 7-14 s old). 0: off
        self.max_queued_s = max_queued_s
        self.max_behind = int(max_behind_s * 1e9)
        self.resync_s = resync_s
        self.jump_quiet_s = jump_quiet_s
        self.clock, self.wall_ns = clock, wall_ns
        self.last: dict[str, int] = {}      # source -> last accepted stamp
        self.seen_at: dict[str, float] = {}  # source -> clock time of its last accepted stamp
        self.fresh_at: dict[str, float] = {}  # source -> clock time at which its last stamp was sent (see _queued_s)
        self.latency_floor: dict[str, int] = {}   # source -> its least publish-to-check latency lately (ns)
        self.hop_floor: dict[str, int] = {}       # source -> its least latency of this hop lately (ns): _stale
        # source -> ("early" or "late", clock time it began): its run of messages dated far off its floor (_excess_s)
        self.latency_runs: dict[str, tuple] = {}
        self.hop_runs: dict[str, tuple] = {}
        self.last_check_at: float | None = None  # clock time of the last check (a gap: this node stalled)
        self.stalled, self.stall_s = False, 0.0  # since a gap over max_queued_s, until a fresh message
        self.interval: dict[str, float] = {}  # source -> its mean time between accepted stamps (clock, s)
        self.present: int | None = None     # the newest accepted stamp (jump_ns is measured from it)
        self.accepted_at = 0.0
        self.pending = None                 # (stamp, source, item): a held backward-jump candidate
        self.rejected = 0
        self.time_jumps = 0
        self.reasons: dict[str, int] = {}

    def reset(self) -> None:
        self.last.clear()
        self.seen_at.clear()
        self.fresh_at.clear()
        self.interval.clear()
        self.present = None
        self.pending = None

    LIVE_INTERVALS = 2.5   # a source is live while heard within this many of its own mean intervals
    SLOW_STEP = 1.5        # stamps may run ahead of the present by this much of the clock time since the last
    MAX_LIVE_S = 10.0      # ... and a source is live for at most this long after it was last heard

    def median_present(self, now: float) -> int:
        """The lower median of the live sources' newest stamps (the newest stamp when none is live): what
        ahead and behind are measured from. One source cannot move it while others keep arriving; with
        one source it is that source's newest stamp."""
        return self._median(now, self._live_stamps(now))[0]

    def _median(self, now: float, live: list) -> tuple:
        """(present, its age) from _live_stamps(now): the median stamp and the clock time since that stamp was
        new (since the last accepted stamp when no source is live)."""
        if not live:
            return self.present, now - self.accepted_at
        t, seen = sorted(live)[(len(live) - 1) // 2]
        return t, now - seen

    def _live_stamps(self, now: float) -> list:
        """(newest stamp, clock time it was sent: fresh_at) of the sources heard within LIVE_INTERVALS of their mean
        interval."""
        live = []
        for src, t in self.last.items():
            iv = self.interval.get(src)
            # by its own pace: 2.5 of its intervals, so a 0.8 Hz sensor is live between its frames (capped
            # at resync_s, they never were, and the resync rule below adopted a stale stream between them)
            window = self.resync_s if iv is None else min(self.MAX_LIVE_S, self.LIVE_INTERVALS * iv)
            if now - self.seen_at[src] <= window:
                live.append((t, self.fresh_at[src]))
        return live

    STALE_ADOPT_S = 3.0   # a source whose every message is stale this long has had its clock stepped: adopted
    MAX_QUEUED_S = 10.0   # a message counts as queued for at most this long (a publisher's odd pub_time_ns is bounded)
    FLOOR_CREEP = 0.02    # the latency floor rises toward a lasting higher latency (a clock step, a looped
    FLOOR_CREEP_NS = 1_000_000   # bag of maps) by 2 % of the gap a message, at least 1 ms
    STALE_CAP_S = 3600.0  # how long a stale message reads as queued at most (MAX_QUEUED_S dates; this reports)

    def _queued_s(self, source, pub_ns) -> tuple:
        """How long this message sat in a queue before this check: its latency from ``pub_ns`` (when its data was
        sent into the graph: a scan's header.pub_time_ns; for a map, its scans' earliest, so the time a stalled
        scar node held them counts too) to this host's wall clock, beyond the least that source has had lately, so
        a clock offset between hosts or a slower path does not count.

        Why (a fault probe, 21st session): a node stopped for seconds (SIGSTOP, a long stall) reads on waking the
        backlog queued during the stop. Dated by its arrival, the backlog made the live messages after it look a
        stall ahead: after any stop over max_ahead_s the live stream was refused, then taken back as a time
        jump that reset every link. Dated by when it was sent, it keeps its age. A source that was late itself
        (its stamps go on where they stopped) sends on arrival, so it is dated as before (review: a date from
        the stamps' pace let a glitch after a source's own stall through).

        Returns (seconds, dating): ``dating`` is what the message teaches about its source's latency, kept
        (``_keep``) only once the message is used. A refused message changes nothing (review, 30th session: a
        refused repeat of Car2's scan dated an hour ahead set Car2's floor an hour back; every real Car2 scan
        then read as queued 10 s, the present as 10 s old, and a Car1 scan 12 s ahead passed as progress:
        Car1's real scans were refused as behind it for 12 s)."""
        return self._excess_s(self.latency_floor, self.latency_runs, source, pub_ns, creep=True)

    def _excess_s(self, floors: dict, runs: dict, source, pub_ns, creep: bool, cap: float | None = None) -> tuple:
        """(latency from ``pub_ns`` to this host's wall clock beyond the least kept in ``floors`` for the source, in s
        and at most ``cap`` or MAX_QUEUED_S; the (floor, run) to keep for the source, ``_keep``).

        ``creep``: the floor rises toward a lasting higher latency (a clock step, a looped bag of maps); else (a
        stalled node's backlog) it stays while the source's messages are over max_queued_s above it. A message
        dated more than MAX_QUEUED_S ahead of the floor (a pub_ns from the future: a broken or hostile sender)
        reads as not queued and leaves the floor: one such message set the floor that far back, and every later
        one looked queued (review, 30th session). A run of such early (or, with creep, over MAX_QUEUED_S late)
        messages that lasts STALE_ADOPT_S is the source's clock stepped, not a queue: the floor is set to its
        latency. ``runs``: each source's current run, (kind, since)."""
        if not isinstance(pub_ns, int) or isinstance(pub_ns, bool) or pub_ns <= 0:
            return 0.0, None
        now, cap = self.clock(), cap or self.MAX_QUEUED_S
        lat = self.wall_ns() - pub_ns
        floor = floors.get(source)
        run = None
        if floor is not None and floor - lat > self.MAX_QUEUED_S * 1e9:
            run = "early"
        elif floor is not None and lat - floor > (self.MAX_QUEUED_S if creep else self.max_queued_s) * 1e9:
            run = "late"
        kind, since = runs.get(source, (None, now))
        since = since if kind == run else now
        if run is not None and now - since >= self.STALE_ADOPT_S:
            floor, run = lat, None          # the source's clock stepped: adopted
        elif run == "early":
            return 0.0, (floor, (run, since))
        elif run == "late" and not creep:
            return min(cap, (lat - floor) / 1e9), (floor, (run, since))
        if floor is not None and lat > floor:
            floor = min(lat, floor + max(self.FLOOR_CREEP_NS, int(self.FLOOR_CREEP * (lat - floor))))
        else:
            floor = lat
        return min(cap, max(0.0, (lat - floor) / 1e9)), (floor, None if run is None else (run, since))

    @staticmethod
    def _keep(floors: dict, runs: dict, source, dating) -> None:
        """Store ``_excess_s``'s (floor, run) for the source (None: the message had no date)."""
        if dating is None:
            return
        floors[source] = dating[0]
        if dating[1] is None:
            runs.pop(source, None)
        else:
            runs[source] = dating[1]

    def _stale(self, source, hop_ns, now: float):
        """The seconds a message sat queued past max_queued_s when it is stale, else None. Stale only after this
        node itself stalled: no check for over max_queued_s (SIGSTOP, a long pause), until a message as fresh as
        its source's usual arrives. A slow upstream frame, a lossless `bag play -r 0` queueing behind a busy node,
        or a looped replay of maps (their sources keep the recording's times) are not this node stalling: a rule
        on age alone refused their good data (review, 23rd session)."""
        last, self.last_check_at = self.last_check_at, now
        if not self.max_queued_s:
            return None
        if last is not None and now - last > self.max_queued_s:
            self.stalled, self.stall_s = True, now - last
        # not capped at MAX_QUEUED_S (a dating bound): a 15 s stop read "sent 10.0 s before". Kept whatever the
        # verdict: the stale rule's refusals are what tell a stepped clock (a lasting run) from a backlog
        excess, dating = self._excess_s(self.hop_floor, self.hop_runs, source, hop_ns, creep=not self.stalled,
                                        cap=self.STALE_CAP_S)
        self._keep(self.hop_floor, self.hop_runs, source, dating)
        if self.stalled and excess > self.max_queued_s:
            return excess
        if excess <= self.max_queued_s:
            self.stalled = False
        return None

    def _accept(self, source, t, now, queued_s: float = 0.0) -> None:
        self.fresh_at[source] = now - queued_s
        self.last[source] = max(t, self.last.get(source, t))
        prev = self.seen_at.get(source)
        if prev is not None and now > prev:
            iv = self.interval.get(source)
            self.interval[source] = now - prev if iv is None else 0.8 * iv + 0.2 * (now - prev)
        self.seen_at[source] = now
        self.present = t if self.present is None else max(self.present, t)
        self.accepted_at = now
        self.pending = None

    def _reject(self, reason) -> Verdict:
        self.rejected += 1
        kind = _NUMBERS.sub("#", reason)[:80]    # reasons carry their figures; counted by kind (a bounded set)
        self.reasons[kind] = self.reasons.get(kind, 0) + 1
        return Verdict(REJECT, reason)

    def _jump(self, source, t, now, replay, why) -> Verdict:
        old = self.present
        self.reset()
        for pt, ps, _ in replay:
            self._accept(ps, pt, now)
        self._accept(source, t, now)
        self.time_jumps += 1
        first = min([t] + [pt for pt, _, _ in replay])
        return Verdict(JUMP, why, (first - old) if old is not None else 0, tuple(item for _, _, item in replay))

    def check(self, source: str, t: int, item=None, pub_ns: int | None = None, hop_ns: int | None = None) -> Verdict:
        """Judge stamp t (ns) of `source`; `item` is handed back in Verdict.replay if this stamp is held and
        later confirmed as the start of a new timeline. ``pub_ns``: when the message's data was sent (wall clock: a
        scan's header.pub_time_ns, a map's scans' earliest), which tells a message read late from a queue
        (_queued_s). ``hop_ns``: when this message itself was sent (a map's header.pub_time_ns; default pub_ns),
        for the stale rule (_stale)."""
        now = self.clock()
        t = int(t)
        queued, dating = self._queued_s(source, pub_ns)
        stale = self._stale(source, pub_ns if hop_ns is None else hop_ns, now)
        if stale is not None:
            v = self._reject(f"{STALE}: it was sent {stale:.1f} s before it was read (more than "
                             f"{self.max_queued_s:g} s, after this node had checked nothing for "
                             f"{self.stall_s:.1f} s: it was stopped or starved)")
            return Verdict(v.action, v.reason, queued_s=stale)
        v = self._judge(source, t, item, now, queued)
        if v.action != REJECT:   # only a message that is used teaches its source's latency
            self._keep(self.latency_floor, self.latency_runs, source, dating)
        return v

    def _judge(self, source: str, t: int, item, now: float, queued: float) -> Verdict:
        """``check``'s verdict on a message that is not stale."""
        if self.present is None:
            if self._too_far_ahead_of_wall(t):
                return self._reject("ahead of the wall clock")
            self._accept(source, t, now, queued)
            return Verdict(OK)
        if self._too_far_ahead_of_wall(t):
            return self._reject("ahead of the wall clock")
        last = self.last.get(source)
        live = self._live_stamps(now)
        present, age = self._median(now, live)
        backward = (last is not None and t < last) or t < present - self.max_behind
        # the stamps may have moved on about as far as the clock has since the present's source was heard:
        # sources slower than 1 / max_ahead_s (a 0.8 Hz sensor, a frame scar took 1.2 s over) are progress, not a jump
        # (review, nineteenth session: each of their frames reset every link's channel state). The larger of
        # max_ahead and SLOW_STEP x that time, not their sum: after a 0.9 s stall of a 10 Hz stream a glitch
        # 0.9 s ahead of the next frame must still be refused. While the others keep arriving that time is a
        # frame period, so a walking or hostile stamp gains nothing.
        ahead = t > present + max(self.max_ahead, int(self.SLOW_STEP * max(0.0, age) * 1e9))
        if not backward and not ahead:
            if last is not None and t == last:
                return self._reject("repeated stamp")
            self._accept(source, t, now, queued)
            return Verdict(OK)
        if now - self.accepted_at >= self.resync_s and not live:
            # the old timeline has gone quiet (no source live by its own pace): whatever arrives now is the stream
            held = [self.pending] if self.pending and abs(self.pending[0] - t) <= self.max_ahead else []
            return self._jump(source, t, now, held, f"no plausible stamp for {self.resync_s:g} s")
        if backward:
            p = self.pending
            # quiet: nothing accepted for jump_quiet_s, and no source is live by its own pace. The fixed time
            # alone fell between every two frames of sensors at 2 Hz or slower, so two stamps of a stale
            # duplicate stream beside them confirmed a jump back to it and the live scans were refused from
            # then on (review, nineteenth session)
            quiet = now - self.accepted_at >= self.jump_quiet_s and not live
            if quiet and p is not None and abs(t - p[0]) <= self.max_ahead and (p[1] != source or t > p[0]):
                return self._jump(source, t, now, [p], "confirmed by a second stamp")
            self.pending = (t, source, item)
            if last is not None and t < last:
                return self._reject(f"{(last - t) / 1e9:.3f} s behind this source's last stamp")
            return self._reject(f"{(present - t) / 1e9:.3f} s behind the present")
        return self._reject(f"{(t - present) / 1e9:.3f} s ahead of the present")

    def _too_far_ahead_of_wall(self, t: int) -> bool:
        wall = self.wall_ns()
        return abs(t - wall) < WALL_CLOCK_WINDOW_NS and t > wall + self.max_ahead


# ------------------------------------------------------------------ content checks
@dataclass(frozen=True)
class Limits:
    max_coord_m: float = 1e4        # world positions (poses, boxes): the scene is a few hundred metres
    max_range_m: float = 1e3        # sensor-frame points: no LiDAR sees a kilometre
    max_speed_mps: float = 150.0
    max_yaw_rad: float = 1e3
    min_extent_m: float = 0.01      # a cloud of >= degenerate_n points inside 1 cm is a broken driver, not a scene
    degenerate_n: int = 10
    max_density: float = 1e4        # scatterers per m^2
    # scatterers a map may ask the channel model for (round(density x cell area), summed): the label holds
    # at most 3 vertices of 64 paths (192), ScaR's maps ~4 a link. The model's clustering grows with the
    # square of the count (1.4 ms for 100 scatterers, 36 ms for 1,000, 4.8 s for 10,000 on the project's
    # CPU), so a map of 9,999 / m^2, or of 1 / m^2 over a 20 km box, stalled the node (issue: hostile input)
    max_scatterers: int = 512
    max_box_m: float = 2e3          # a box side: the VR of two vehicles, 7-136 m in the data
    # points in one sweep: a 128-beam sensor gives ~260k, the simulator ~50k. Scar's features cost goes with
    # the points, so 2M-point scans from one vehicle at 10 Hz held every link at 0.9 Hz (review, nineteenth
    # session); the message limit alone (64 MiB) lets 5.5M through
    max_points: int = 1_000_000


LIMITS = Limits()


def _finite_within(a, bound) -> bool:
    a = np.asarray(a, np.float64)
    return bool(np.isfinite(a).all() and (np.abs(a) <= bound).all())


def check_pose(pose, velocity, lim: Limits = LIMITS, what: str = "") -> str | None:
    pose = np.asarray(pose, np.float64).reshape(-1)
    if pose.size < 3 or not _finite_within(pose[:3], lim.max_coord_m):
        return f"{what}pose not finite or beyond {lim.max_coord_m:g} m"
    if pose.size > 3 and not _finite_within(pose[3:], lim.max_yaw_rad):
        return f"{what}yaw not finite"
    v = np.asarray(velocity, np.float64).reshape(-1)
    if not np.isfinite(v).all() or float(np.linalg.norm(v)) > lim.max_speed_mps:
        return f"{what}velocity not finite or above {lim.max_speed_mps:g} m/s"
    return None


POSE_JUMP_MARGIN_M = 5.0     # localisation noise and a stopped car nudged: never a jump below this
POSE_JUMP_SPEED_FACTOR = 1.5  # the faster of the two reported speeds, with room for acceleration


def implausible_motion(p0, v0, t0_s: float, p1, v1, t1_s: float) -> float | None:
    """The distance (m) a body's position moved between two stamps if its reported speeds cannot explain it
    (a GNSS/SLAM relocalisation, a teleported pose), else None. The motion allowed is
    POSE_JUMP_SPEED_FACTOR x the faster speed x the time between them, + POSE_JUMP_MARGIN_M."""
    d = float(np.linalg.norm(np.subtract(np.asarray(p1, np.float64)[:3], np.asarray(p0, np.float64)[:3])))
    speed = max(float(np.linalg.norm(v0)), float(np.linalg.norm(v1)))
    allowed = POSE_JUMP_SPEED_FACTOR * speed * max(0.0, t1_s - t0_s) + POSE_JUMP_MARGIN_M
    return d if d > allowed else None


def check_scan(points, pose, velocity, lim: Limits = LIMITS) -> str | None:
    """None if a LiDAR scan is usable, else why not. Empty and sparse clouds are usable."""
    bad = check_pose(pose, velocity, lim)
    if bad:
        return bad
    pts = np.asarray(points)
    if len(pts) > lim.max_points:
        return f"{len(pts)} points, more than {lim.max_points} in one sweep"
    if pts.size:
        # Whole-array min and max decide finiteness (a NaN propagates through both, an inf shows in one) and
        # range; the extent is taken per column (1-D strided reductions). The element-wise isfinite/abs passes
        # and the axis-0 reductions of [N, 3] cost ~0.7 ms a scan, on the scar node's critical path
        # (issue 13). The slow count runs only for a rejected scan.
        lo, hi = float(pts.min()), float(pts.max())
        if not (np.isfinite(lo) and np.isfinite(hi)):
            return f"{int((~np.isfinite(pts).all(axis=1)).sum())} non-finite point(s)"
        if max(abs(lo), abs(hi)) > lim.max_range_m:
            return f"point(s) beyond {lim.max_range_m:g} m"
        if len(pts) >= lim.degenerate_n and pts.ndim == 2:
            extent = max(float(pts[:, i].max() - pts[:, i].min()) for i in range(pts.shape[1]))
            if extent < lim.min_extent_m:
                return f"degenerate cloud: {len(pts)} points within {lim.min_extent_m * 100:g} cm"
    return None


def check_density_map(density, box, features, tx_pose, rx_pose, tx_vel, rx_vel, n_valid: int = 0,
                      lim: Limits = LIMITS) -> str | None:
    """None if a ScattererMap can drive the channel model, else why not."""
    if n_valid < 0:
        return f"n_valid {n_valid} is negative"
    for what, p, v in (("tx ", tx_pose, tx_vel), ("rx ", rx_pose, rx_vel)):
        bad = check_pose(p, v, lim, what)
        if bad:
            return bad
    d = np.asarray(density, np.float64)
    if d.size == 0 or not np.isfinite(d).all() or d.min() < 0 or d.max() > lim.max_density:
        return "density not finite, negative or huge"
    b = np.asarray(box, np.float64).reshape(-1)
    if b.size != 4 or not _finite_within(b, lim.max_coord_m) or not (b[2] > b[0] and b[3] > b[1]):
        return "box not finite, beyond range or empty"
    if max(b[2] - b[0], b[3] - b[1]) > lim.max_box_m:
        return f"box side over {lim.max_box_m:g} m"
    if d.ndim == 2:
        # the channel model's own count: round(density x cell area) per cell (scatterers.counts_from_density)
        n = float(np.rint(d * ((b[2] - b[0]) / d.shape[0]) * ((b[3] - b[1]) / d.shape[1])).sum())
        if n > lim.max_scatterers:
            return f"{n:.0f} scatterers asked for, at most {lim.max_scatterers}"
    f = np.asarray(features)
    if f.size == 0 or not np.isfinite(f).all() or float(np.abs(f).max()) > 1e9:
        return "features not finite or huge"
    return None


def check_provenance(tx: str, rx: str, sources, timings) -> str | None:
    """None if what a derived message says of where it came from may be passed on: its sources are its link's
    scans (the Tx scan, then the Rx scan, as msgs/README.md says; none from a producer that keeps no record) and
    every timing is a finite number. A review (30th session) sent maps with NaN / inf timings, and maps whose
    sources were Car9 and Nobody on link Car1-Car2: channel passed both on in its ChannelStates, and a
    subscriber's latency from the sources read other vehicles' scans."""
    names = [s.vehicle for s in sources]
    if names and names != [tx, rx]:
        return f"sources are scans of {names}, not of its link's {tx} and {rx}"
    return _bad_timing(timings)


def _bad_timing(timings) -> str | None:
    """Why a timings_ms map may not be passed on (a value that is not a finite number), or None."""
    for k, v in (timings or {}).items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return f"timings_ms[{k!r}] = {v!r}: not a finite number"
    return None


def check_channel_state(delay, gain, doppler, summary, timings=None) -> str | None:
    """None if a ChannelState may be published. Everything finite, except k_factor_db, whose
    -inf (no LoS power: the LiDAR sees the LoS blocked) and +inf (LoS only) are documented values."""
    for name, a in (("delay_s", delay), ("gain", gain), ("doppler_hz", doppler)):
        if not np.isfinite(np.asarray(a)).all():
            return f"{name} not finite"
    for k, v in summary.items():
        if math.isnan(v) or (math.isinf(v) and k != "k_factor_db"):
            return f"summary {k} = {v}"
    return _bad_timing(timings)
