"""Aligned sensor frames -> the fields of somv2v LidarScans (level points, x/y/z/yaw pose, velocity)."""
from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass

import numpy as np

from .errors import LogFormatError
from .frames import level
from .timeline import Aligned, velocities_from_poses

log = logging.getLogger("somv2v.io")

DEFAULT_SENSOR_HEIGHT_M = 1.75   # the car mount of the shipped crossroad scenario


@dataclass
class ScanRecord:
    vehicle: str
    stamp_ns: int
    seq: int
    pose: np.ndarray       # float64 [4]
    velocity: np.ndarray   # float64 [3]
    points: np.ndarray     # float32 [N, 3]


def parse_origin(text: str | None):
    """'none' | 'first' | 'X,Y,Z' -> None | 'first' | array."""
    if text in (None, "", "none"):
        return None
    if text == "first":
        return "first"
    try:
        v = np.array([float(x) for x in str(text).split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise LogFormatError(f"origin {text!r}: use none, first or X,Y,Z (metres)")
    return v


def world_origin(aligned: Aligned, origin, sensor_height_m: float = DEFAULT_SENSOR_HEIGHT_M) -> np.ndarray:
    """The world point that becomes (0, 0, 0). 'first': under the first vehicle's first pose, so that
    its sensor sits sensor_height_m above z = 0 (somv2v's ground plane: the features drop z < 0.2 m)."""
    if origin is None:
        return np.zeros(3)
    if isinstance(origin, str):
        v = sorted(aligned.frames)[0]
        p = aligned.frames[v][0].pose[:3, 3]
        return np.array([p[0], p[1], p[2] - sensor_height_m])
    return np.asarray(origin, float)


class _LazyPoints:
    """Points of the kept frames, read through their loaders in tick order; each kept only until its last use."""

    def __init__(self, aligned: Aligned, vehicles):
        self.keys, self.uses = {}, Counter()
        for k in range(len(aligned.stamps_ns)):
            for v in vehicles:
                f = aligned.frames[v][k]
                if f.points is None:
                    self.keys.setdefault(id(f.loader), (f.loader, []))[1].append(f.key)
                    self.uses[(id(f.loader), f.key)] += 1
        self.streams, self.pending = {}, {}

    def of(self, f):
        if f.points is not None:
            return f.points
        lid = id(f.loader)
        if lid not in self.streams:
            loader, keys = self.keys[lid]
            self.streams[lid] = loader.stream(keys)
        while (lid, f.key) not in self.pending:
            try:
                key, pts = next(self.streams[lid])
            except StopIteration:
                raise LogFormatError(f"{f.source}: the frame at t = {f.stamp_ns / 1e9:.3f} s was not there "
                                     "when read again") from None
            if (lid, key) in self.uses:
                self.pending[(lid, key)] = pts
        pts = self.pending[(lid, f.key)]
        self.uses[(lid, f.key)] -= 1
        if self.uses[(lid, f.key)] == 0:
            del self.pending[(lid, f.key)]
        return pts


def _km(metres: float) -> str:
    """A distance in km for a message: 1,234.5 up to a million km, then 1.2e+300 (a pose of 1e300 m printed 300
    digits: review, 30th session)."""
    km = metres / 1e3
    return f"{km:,.1f}" if km < 1e6 else f"{km:.2g}"


def _check_in_reach(vehicle, stamp_ns, pose4) -> None:
    """The pose's distance from the origin against the graph's input limit (input_guard.LIMITS.max_coord_m, which
    check_pose applies): geo-referenced poses (UTM,
    KITTI's Mercator metres, a ROS `map` frame in UTM) imported without an origin made a bag whose every scan the
    scar node rejected, 'beyond 10000 m', after an import that had said nothing (a client probe, 21st session)."""
    from somv2v.input_guard import LIMITS
    far = float(np.abs(pose4[:3]).max())
    # the distance only: one odd GNSS row (a speed over the graph's limit) is scar's to reject, scan by scan,
    # not a reason to refuse the whole log (review)
    if far > LIMITS.max_coord_m:
        raise LogFormatError(f"vehicle {vehicle} at t = {stamp_ns / 1e9:.3f} s: the sensor is {_km(far)} km "
                             f"from the world origin, and the graph refuses poses beyond "
                             f"{LIMITS.max_coord_m / 1e3:g} km: import with --origin first (or --origin X,Y,Z near "
                             f"the log)")


def records(aligned: Aligned, origin=None, sensor_height_m: float = DEFAULT_SENSOR_HEIGHT_M):
    """Yield ScanRecords frame by frame (every vehicle of a tick, then the next tick)."""
    for v, fr in aligned.frames.items():
        missing = [f for f in fr if f.pose is None]
        if missing:
            raise LogFormatError(f"vehicle {v}: no pose for the frame at t = {missing[0].stamp_ns / 1e9:.3f} s"
                                 + (f" ({missing[0].source})" if missing[0].source else ""))
        velocities_from_poses(fr)
    o = world_origin(aligned, origin, sensor_height_m)
    vehicles = sorted(aligned.frames)
    points = _LazyPoints(aligned, vehicles)
    at_sensor = Counter()
    for k, stamp in enumerate(aligned.stamps_ns):
        for v in vehicles:
            f = aligned.frames[v][k]
            raw = no_return_dropped(points.of(f), at_sensor, v)
            pts, pose4 = level(raw, f.pose)
            pose4[:3] -= o
            if not np.isfinite(pose4).all() or not np.isfinite(f.velocity).all():
                raise LogFormatError(f"vehicle {v}: pose or velocity is not finite at t = {f.stamp_ns / 1e9:.3f} s")
            _check_in_reach(v, f.stamp_ns, pose4)
            yield ScanRecord(v, int(stamp), k, pose4, np.asarray(f.velocity, float), pts)
    for v, n in sorted(at_sensor.items()):
        log.warning("vehicle %s: dropped %d point(s) within %g m of the sensor (a driver's no-return: ouster-ros "
                    "and others write (0, 0, 0) where a beam saw nothing)", v, n, NO_RETURN_M)


NO_RETURN_M = 0.01   # closer to the sensor than any LiDAR measures (their minimum range is tens of cm)


def no_return_dropped(points: np.ndarray, counts: Counter, vehicle: str) -> np.ndarray:
    """The points farther than NO_RETURN_M from the sensor; those dropped are counted in ``counts[vehicle]``.
    Kept, they sat exactly on the vehicle's antenna, inside every filter of the features (a logs review, 31st
    session: 100 of an Ouster scan's 500 points, all on the Tx)."""
    if len(points) == 0:
        return points
    near = np.einsum("ij,ij->i", points, points) < NO_RETURN_M ** 2
    if not near.any():
        return points
    counts[vehicle] += int(near.sum())
    return points[~near]
