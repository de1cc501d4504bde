"""Put logged sensor frames on somv2v's frame clock.

somv2v's nodes pair the scans of a frame by equal stamps at 10 Hz. Logged sensors run at
their own rate (SynthSoM 20 Hz, a VLP-16 at 5-20 Hz) and are not synchronised. `align`
lays a clock of `rate_hz` from the first instant every vehicle has data, takes for each
tick the frame of each vehicle nearest to it, and keeps the tick only when every vehicle
has one within `max_skew_s`. The kept scans all get the tick as their stamp (so the graph
pairs them); each keeps the pose measured at its own time of capture.
"""
from __future__ import annotations

import logging
import math

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .errors import LogFormatError, shared_stamps

log = logging.getLogger("somv2v.io")

MAX_POSE_GAP_S = 0.5   # a sweep's pose comes from a pose at most this far (interpolated, or held at a track's end)


class PoseGap(LogFormatError):
    """No pose for a sweep inside a gap of a pose track (``gap``: the poses' stamps either side, ns)."""

    def __init__(self, text, gap):
        super().__init__(text)
        self.gap = gap


@dataclass
class SensorFrame:
    stamp_ns: int
    points: np.ndarray | None   # float32 [N, 3], sensor frame (REP 103); None = read later by `loader`
    pose: np.ndarray | None = None      # float64 4x4 sensor -> world, or None (from a PoseTrack)
    velocity: np.ndarray | None = None  # float64 [3] world frame m/s, or None (from poses)
    source: str = ""            # file / topic the frame came from (for messages)
    loader: object = None       # a Loader that yields this frame's points by `key`, for frames kept on the clock
    key: object = None


class Loader:
    """Reads the points of the frames that alignment kept, only then: a long log never sits in memory.

    stream(keys) yields (key, points) for the keys given (in that order for files; in log order for a
    bag that is read through once more)."""

    def stream(self, keys):
        raise NotImplementedError


class FileLoader(Loader):
    def __init__(self, read):
        self.read = read

    def stream(self, keys):
        for k in dict.fromkeys(keys):   # each file once, in the order asked
            yield k, self.read(k)


@dataclass
class PoseTrack:
    """Timed sensor poses (4x4) with interpolation and velocities."""
    stamps_ns: np.ndarray
    poses: np.ndarray                      # [M, 4, 4]
    velocities: np.ndarray | None = None   # [M, 3] world frame, when the log has them
    name: str = "poses"
    _slerp: object = field(default=None, repr=False)

    def __post_init__(self):
        order = np.argsort(self.stamps_ns, kind="stable")
        self.stamps_ns = np.asarray(self.stamps_ns, np.int64)[order]
        self.poses = np.asarray(self.poses, float)[order]
        if self.velocities is not None:
            self.velocities = np.asarray(self.velocities, float)[order]
        if len(self.stamps_ns) == 0:
            raise LogFormatError(f"{self.name}: no poses")

    def _t(self, stamp_ns):
        return (np.asarray(stamp_ns, np.int64) - self.stamps_ns[0]) / 1e9

    def at(self, stamp_ns: int, max_gap_s: float = MAX_POSE_GAP_S) -> np.ndarray:
        """Pose at a time: linear in position, slerp in rotation; beyond the ends by at most max_gap_s, and
        between two poses at most 2 * max_gap_s apart (so a sweep is never over max_gap_s from a pose). A
        localisation dropout of 1.5 s was bridged by a straight line while the car turned: sweeps in it 0.4-1.7 m
        off, silently (a logs review, 31st session)."""
        s = self.stamps_ns
        if stamp_ns < s[0] - max_gap_s * 1e9 or stamp_ns > s[-1] + max_gap_s * 1e9:
            raise LogFormatError(f"{self.name}: no pose near t = {stamp_ns / 1e9:.3f} s "
                                 f"(poses cover {s[0] / 1e9:.3f} .. {s[-1] / 1e9:.3f} s)")
        if len(s) == 1 or stamp_ns <= s[0]:
            return self.poses[0].copy()
        if stamp_ns >= s[-1]:
            return self.poses[-1].copy()
        i = int(np.searchsorted(s, stamp_ns))
        if s[i] == stamp_ns:
            return self.poses[i].copy()
        if s[i] - s[i - 1] > 2 * max_gap_s * 1e9:
            raise PoseGap(f"{self.name}: no pose near t = {stamp_ns / 1e9:.3f} s (a gap in the poses from "
                          f"{s[i - 1] / 1e9:.3f} to {s[i] / 1e9:.3f} s, over the {2 * max_gap_s:g} s interpolated "
                          f"across)", (int(s[i - 1]), int(s[i])))
        a = (stamp_ns - s[i - 1]) / (s[i] - s[i - 1])
        T = np.eye(4)
        T[:3, 3] = (1 - a) * self.poses[i - 1][:3, 3] + a * self.poses[i][:3, 3]
        rots = Rotation.from_matrix(self.poses[i - 1:i + 1, :3, :3])
        T[:3, :3] = Slerp([0.0, 1.0], rots)([a]).as_matrix()[0]
        return T

    def velocity(self, stamp_ns: int) -> np.ndarray:
        """World-frame velocity: the log's own if it has one, else the central difference of positions."""
        s = self.stamps_ns
        i = int(np.clip(np.searchsorted(s, stamp_ns), 0, len(s) - 1))
        if i > 0 and abs(s[i - 1] - stamp_ns) < abs(s[i] - stamp_ns):
            i -= 1
        if self.velocities is not None:
            return self.velocities[i].copy()
        return diff_velocity(s, self.poses[:, :3, 3], i)


def diff_velocity(stamps_ns, positions, i: int, max_gap_s: float = 2 * MAX_POSE_GAP_S) -> np.ndarray:
    """Velocity at sample i from its neighbours' positions: the central difference, or the one-sided one where a
    neighbour is over max_gap_s away (a clock jump or a log gap: the central difference across a 1-hour jump
    gave 0 m/s to a car at 8 m/s, a logs review, 31st session); zero when neither neighbour is near."""
    near = [j for j in (i - 1, i + 1)   # a neighbour of the same stamp (one sweep on two ticks) tells nothing
            if 0 <= j < len(stamps_ns) and 0 < abs(int(stamps_ns[j]) - int(stamps_ns[i])) <= max_gap_s * 1e9]
    if not near:
        return np.zeros(3)
    lo, hi = (near[0], near[-1]) if len(near) == 2 else tuple(sorted((i, near[0])))
    return (np.asarray(positions[hi], float) - np.asarray(positions[lo], float)) / ((int(stamps_ns[hi]) - int(stamps_ns[lo])) / 1e9)


def pose_frames(frames: list[SensorFrame], set_pose, what: str) -> None:
    """``set_pose(frame)`` for each frame, which raises LogFormatError where its pose source has no pose. Sweeps
    without a pose are dropped from ``frames`` (in place), with one warning: before the poses begin or after
    they end (a LiDAR driver that starts before the localisation, a /tf that begins a second after the first
    clouds, is common in real logs and stopped the whole import: a client probe, 21st session), and in a gap of
    the poses (a localisation dropout: a logs review, 31st session, found it bridged by a straight line). A log
    with no sweep posed is an error."""
    bad = []
    for i, f in enumerate(frames):
        try:
            set_pose(f)
        except LogFormatError as exc:
            bad.append((i, exc))
    if not bad:
        return
    n, at = len(frames), {i for i, _ in bad}
    if len(at) == n:
        raise bad[0][1]
    lead = next(i for i in range(n) if i not in at)
    trail = next(k for k in range(n) if (n - 1 - k) not in at)
    inner = [(i, exc) for i, exc in bad if lead <= i < n - trail]
    kept = [f for i, f in enumerate(frames) if i not in at]
    # which pose source ran out: a chain of /tf edges has several, and "its last pose" blamed the whole chain
    # when one edge of it ended (a logs probe, 22nd session)
    why = str(bad[0][1] if lead else bad[-1][1]).split(": no pose near")[0]
    parts = [f"{lead} sweep(s) before its first pose"] * bool(lead) + [f"{trail} after its last"] * bool(trail)
    if inner:
        gaps = sorted({exc.gap for _, exc in inner if isinstance(exc, PoseGap)}, key=lambda g: g[0] - g[1])
        longest = f", the longest {gaps[0][0] / 1e9:.3f} .. {gaps[0][1] / 1e9:.3f} s" if gaps else ""
        parts.append(f"{len(inner)} in {len(gaps) or 'its'} gap(s) of the poses{longest}")
        why = str(inner[0][1]).split(": no pose near")[0]
    log.warning("%s: dropped %s (%s has none there); kept %d (%.3f .. %.3f s)", what, " and ".join(parts), why,
                len(kept), kept[0].stamp_ns / 1e9, kept[-1].stamp_ns / 1e9)
    frames[:] = kept


def attach_poses(frames: list[SensorFrame], track: PoseTrack, mount: np.ndarray | None = None) -> None:
    """Fill each frame's pose (and velocity) from a track, with a static mount (track body -> sensor); sweeps
    beyond either end of the track are dropped (pose_frames)."""
    M = np.eye(4) if mount is None else mount

    def set_pose(f):
        if f.pose is None:
            f.pose = track.at(f.stamp_ns) @ M
        if f.velocity is None:
            f.velocity = track.velocity(f.stamp_ns)
    pose_frames(frames, set_pose, track.name)


def velocities_from_poses(frames: list[SensorFrame]) -> None:
    """Velocity of frames that have a pose but no velocity: difference of positions (diff_velocity)."""
    if all(f.velocity is not None for f in frames):
        return
    stamps = [f.stamp_ns for f in frames]
    positions = [f.pose[:3, 3] for f in frames]
    for i, f in enumerate(frames):
        if f.velocity is None:
            f.velocity = diff_velocity(stamps, positions, i)


@dataclass
class Aligned:
    stamps_ns: list[int]
    frames: dict[str, list[SensorFrame]]   # vehicle -> one frame per kept tick
    dropped: int                           # ticks left out (some vehicle beyond the skew)
    # vehicle -> kept ticks that had two or more of its sweeps within the skew (one was kept, the others left out):
    # two runs of stamps overlapping, as a sensor restart's (a fault review, 30th session: an exported bag with a
    # restart re-imported without 20 of its 80 sweeps, and said nothing)
    crowded: dict = field(default_factory=dict)
    unused: dict = field(default_factory=dict)   # vehicle -> its sweeps on no kept tick


PHASE_TICKS = 600   # the ticks (a minute at 10 Hz) a clock phase is judged on
PHASE_STEPS = 100   # phases tried across one period


def clock_phase(stamps: dict, t0: int, t_end: int, period: int, skew_ns: float) -> int:
    """The offset from t0 (within half a period) of the frame clock that keeps the most ticks, then the smallest
    summed skew, then the nearest to t0. The clock was laid on the phase of the sensor that started last, so two
    free-running LiDARs 30-70 ms out of phase at 10 Hz had no tick within 25 ms of both: the whole import was
    refused, where a tick between them keeps every pair (a logs review, 31st session). Sensors in phase (the
    simulator's) keep t0."""
    k = np.arange(max(1, min(PHASE_TICKS, (t_end - t0) // period + 1)), dtype=np.int64)
    best, best_off = None, 0
    for off in sorted(range(-period // 2, period // 2, max(1, period // PHASE_STEPS)), key=abs):
        ticks = t0 + off + k * period
        worst = np.zeros(len(ticks))
        for s in stamps.values():
            i = np.clip(np.searchsorted(s, ticks), 1, len(s) - 1) if len(s) > 1 else np.zeros(len(ticks), int)
            d = np.abs(s[i] - ticks)
            if len(s) > 1:
                d = np.minimum(d, np.abs(s[i - 1] - ticks))
            worst = np.maximum(worst, d)
        kept = worst <= skew_ns
        score = (int(kept.sum()), -float(worst[kept].sum()))
        if best is None or score > best:   # sorted by |off|: a tie keeps the offset nearer t0
            best, best_off = score, off
    return int(best_off)


MIN_RATE_HZ, MAX_RATE_HZ = 1e-3, 1e4   # the output clock: a period between 0.1 ms and 1000 s
MAX_TICKS = 10_000_000                  # 11.6 days of a 10 Hz clock


def align(per_vehicle: dict[str, list[SensorFrame]], rate_hz: float = 10.0, max_skew_s: float = 0.02,
          start_ns: int | None = None) -> Aligned:
    if not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
        raise LogFormatError(f"rate {rate_hz} Hz: must be between {MIN_RATE_HZ:g} and {MAX_RATE_HZ:g}")
    if not (math.isfinite(max_skew_s) and max_skew_s >= 0):
        raise LogFormatError(f"max skew {max_skew_s} s: must be a finite number >= 0")
    stamps = {}
    for v, fr in per_vehicle.items():
        if not fr:
            raise LogFormatError(f"vehicle {v}: no LiDAR frames in the input")
        fr.sort(key=lambda f: f.stamp_ns)
        stamps[v] = np.array([f.stamp_ns for f in fr], np.int64)
        n_same = shared_stamps(stamps[v])
        if n_same:
            raise LogFormatError(f"vehicle {v}: {n_same + 1} of {len(fr)} sweeps share a stamp "
                                 f"({fr[0].source or 'its input'}: header stamps unset?)")
    period = int(round(1e9 / rate_hz))
    t0 = max(int(s[0]) for s in stamps.values()) if start_ns is None else int(start_ns)
    t_end = min(int(s[-1]) for s in stamps.values())
    # one unset (0) or broken stamp among epoch times made the clock below step through 1.7e9 s at 10 Hz
    # (review, eighteenth session: the import hung): a span of more ticks than a day of logs is refused
    if (t_end - t0) / period > MAX_TICKS:
        # the widest gap between two sweeps of one vehicle: where the wrong stamp sits (a span > 0 needs a
        # vehicle of two sweeps or more)
        v = max((v for v, s in stamps.items() if len(s) > 1), key=lambda v: np.diff(stamps[v]).max())
        i = int(np.diff(stamps[v]).argmax())
        gap = int(stamps[v][i + 1] - stamps[v][i])
        raise LogFormatError(f"the sweeps' stamps span {(t_end - t0) / 1e9:.4g} s, over {MAX_TICKS} ticks at "
                             f"{rate_hz:g} Hz; vehicle {v}'s sweeps {i} and {i + 1} are {gap / 1e9:.4g} s apart "
                             f"(at {stamps[v][i] / 1e9:.6g} and {stamps[v][i + 1] / 1e9:.6g} s): an unset or wrong "
                             f"stamp? ({per_vehicle[v][0].source or 'its input'})")
    skew_ns = max_skew_s * 1e9
    out = Aligned([], {v: [] for v in per_vehicle}, 0)
    # a frame a little earlier than t0 may still be within the skew of the first tick
    tick = t0 if start_ns is not None else t0 + clock_phase(stamps, t0, t_end, period, skew_ns)
    while tick <= t_end + skew_ns:
        picks = {}
        for v, s in stamps.items():
            i = int(np.searchsorted(s, tick))
            cand = [j for j in (i - 1, i) if 0 <= j < len(s)]
            j = min(cand, key=lambda j: abs(int(s[j]) - tick))
            if abs(int(s[j]) - tick) <= skew_ns:
                picks[v] = j
        if len(picks) == len(stamps):
            out.stamps_ns.append(tick)
            for v, j in picks.items():
                out.frames[v].append(per_vehicle[v][j])
                sv = stamps[v]
                within = int(np.searchsorted(sv, tick + skew_ns, "right") - np.searchsorted(sv, tick - skew_ns, "left"))
                if within > 1:
                    out.crowded[v] = out.crowded.get(v, 0) + 1
        else:
            out.dropped += 1
        tick += period
    if not out.stamps_ns:
        spans = ", ".join(f"{v} {s[0] / 1e9:.3f}..{s[-1] / 1e9:.3f} s" for v, s in stamps.items())
        raise LogFormatError(f"no common frame within {max_skew_s * 1e3:g} ms skew at {rate_hz:g} Hz ({spans}); "
                             f"a wider skew: --max-skew-ms")
    out.unused = {v: len(stamps[v]) - len({id(f) for f in out.frames[v]}) for v in per_vehicle}
    return out
