"""KITTI raw and odometry sequences (the devkit's file layout; no library needed beyond numpy).

Raw (`2011_09_26_drive_0001_sync/`): velodyne_points/data/NNNNNNNNNN.bin (float32 x, y, z,
reflectance) with velodyne_points/timestamps.txt, and oxts/data/*.txt (30 values: lat, lon,
alt, roll, pitch, yaw, vn, ve, vf, vl, vu, ...) with oxts/timestamps.txt. The IMU pose is
the devkit's Mercator projection (scale from the first latitude); the LiDAR pose is
IMU pose @ inv(T_imu->velo) from calib_imu_to_velo.txt (in the sequence or its date folder),
identity when absent. Velocity: vf, vl, vu (vehicle frame) rotated into the world.
Odometry (`sequences/NN/`): velodyne/*.bin, times.txt, calib.txt (Tr: velo -> cam0) and
poses/NN.txt (cam0 poses, 3x4 per line). The poses are rebased into the first LiDAR
frame, so the world is REP 103 (x forward, y left, z up) with the LiDAR at the origin.
"""
from __future__ import annotations

from datetime import datetime
from pathlib import Path

import numpy as np

from .errors import MAX_STAMP_S, LogFormatError, first_bad_time, read_text
from .frames import pose_matrix
from .sequence import kitti_rows, natural_sorted
from .timeline import FileLoader, SensorFrame

EARTH_RADIUS_M = 6378137.0


def read_bin(path) -> np.ndarray:
    a = np.fromfile(path, np.float32)
    if a.size % 4:
        raise LogFormatError(f"{path}: {a.size * 4} bytes is not a whole number of (x, y, z, r) float32 points")
    pts = a.reshape(-1, 4)[:, :3]
    return np.ascontiguousarray(pts[np.isfinite(pts).all(1)])


def _timestamps(path) -> np.ndarray:
    if not Path(path).is_file():
        raise LogFormatError(f"{path}: missing (KITTI raw timestamps)")
    out = []
    for i, line in enumerate(read_text(path).splitlines()):
        if not line.strip():
            continue
        try:
            day, frac = line.strip().split(".") if "." in line else (line.strip(), "0")
            t = datetime.fromisoformat(day).replace(tzinfo=None)
            epoch = int((t - datetime(1970, 1, 1)).total_seconds())
            out.append(epoch * 1_000_000_000 + int(frac.ljust(9, "0")[:9]))
        except ValueError:
            raise LogFormatError(f"{path}:{i + 1}: {line.strip()!r} is not a timestamp") from None
    return np.array(out, np.int64)


def _numbers(path) -> np.ndarray:
    """The whitespace-separated numbers of a text file, or LogFormatError naming it (not numpy's ValueError)."""
    try:
        return np.array(read_text(path).split(), float)
    except ValueError as exc:   # UnicodeDecodeError too
        raise LogFormatError(f"{path}: not a list of numbers ({str(exc).splitlines()[0][:120]})") from None


def _table(path, ndmin: int) -> np.ndarray:
    """np.loadtxt of a numeric KITTI file, or LogFormatError naming it (ragged rows, words, an empty file)."""
    import warnings
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # numpy's "empty input file" warning: the error below says it
            a = np.loadtxt(path, ndmin=ndmin)
    except ValueError as exc:
        raise LogFormatError(f"{path}: not a table of numbers ({str(exc).splitlines()[0][:120]})") from None
    if a.size == 0:
        raise LogFormatError(f"{path}: empty")
    return a


def _inverse(T: np.ndarray, path) -> np.ndarray:
    """The inverse of a calibration transform, or LogFormatError naming its file (a zero rotation)."""
    if not np.isfinite(T).all() or abs(np.linalg.det(T[:3, :3])) < 1e-6:
        raise LogFormatError(f"{path}: the calibration's rotation is not finite or singular")
    return np.linalg.inv(T)


def _calib_file(path):
    """key: values dict of a KITTI calib file."""
    out = {}
    for line in read_text(path).splitlines():
        key, sep, rest = line.partition(":")
        if sep:
            try:
                out[key.strip()] = np.array([float(x) for x in rest.split()])
            except ValueError:
                pass
    return out


def _rt(c, path) -> np.ndarray:
    if "R" not in c or "T" not in c or c["R"].size != 9 or c["T"].size != 3:
        raise LogFormatError(f"{path}: needs R (9 values) and T (3 values)")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = c["R"].reshape(3, 3), c["T"]
    return T


def oxts_poses(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IMU poses (devkit convertOxtsToPose, without rebasing) and world velocities from OXTS rows."""
    lat, lon, alt, roll, pitch, yaw = (rows[:, i] for i in range(6))
    scale = np.cos(np.radians(lat[0]))
    x = scale * np.radians(lon) * EARTH_RADIUS_M
    y = scale * EARTH_RADIUS_M * np.log(np.tan(np.radians(90.0 + lat) / 2.0))
    poses = np.array([pose_matrix((x[i], y[i], alt[i]), rpy=(roll[i], pitch[i], yaw[i])) for i in range(len(rows))])
    vel = np.einsum("nij,nj->ni", poses[:, :3, :3], rows[:, 8:11])
    return poses, vel


def read_raw(seq_dir) -> list[SensorFrame]:
    d = Path(seq_dir)
    vdir, odir = d / "velodyne_points", d / "oxts"
    if not (vdir / "data").is_dir():
        raise LogFormatError(f"{d}: no velodyne_points/data (not a KITTI raw sequence)")
    if not (odir / "data").is_dir():
        raise LogFormatError(f"{d}: no oxts/data: KITTI raw needs the OXTS poses")
    bins = natural_sorted((vdir / "data").glob("*.bin"))
    stamps = _timestamps(vdir / "timestamps.txt")
    if len(stamps) < len(bins):
        raise LogFormatError(f"{vdir / 'timestamps.txt'}: {len(stamps)} stamps for {len(bins)} scans")
    stamps = stamps[kitti_rows(bins, len(stamps), vdir / "timestamps.txt")]   # by each file's number
    oxts_files = natural_sorted((odir / "data").glob("*.txt"))
    rows = []
    for f in oxts_files:
        v = _numbers(f)
        if v.size < 11:
            raise LogFormatError(f"{f}: {v.size} values, KITTI OXTS has 30")
        rows.append(v)
    if not rows:
        raise LogFormatError(f"{odir / 'data'}: no OXTS files (a missing pose)")
    o_stamps = _timestamps(odir / "timestamps.txt")
    if len(o_stamps) < len(rows):   # the pose track would have used the first stamps only: a parked car
        raise LogFormatError(f"{odir / 'timestamps.txt'}: {len(o_stamps)} stamps for {len(rows)} OXTS files")
    o_stamps = o_stamps[kitti_rows(oxts_files, len(o_stamps), odir / "timestamps.txt")]
    imu, vel = oxts_poses(np.array(rows))
    calib = next((p for p in (d / "calib_imu_to_velo.txt", d.parent / "calib_imu_to_velo.txt") if p.is_file()), None)
    velo_in_imu = _inverse(_rt(_calib_file(calib), calib), calib) if calib else np.eye(4)
    from .timeline import PoseTrack
    track = PoseTrack(o_stamps, imu, vel, name=f"{odir}")
    loader = FileLoader(read_bin)
    return [SensorFrame(int(stamps[i]), None, track.at(int(stamps[i])) @ velo_in_imu,
                        track.velocity(int(stamps[i])), str(b), loader, b) for i, b in enumerate(bins)]


def read_odometry(seq_dir, poses_file=None) -> list[SensorFrame]:
    d = Path(seq_dir)
    if not (d / "velodyne").is_dir():
        raise LogFormatError(f"{d}: no velodyne/ folder (not a KITTI odometry sequence)")
    for name in ("times.txt", "calib.txt"):
        if not (d / name).is_file():
            raise LogFormatError(f"{d / name}: missing (KITTI odometry)")
    pf = Path(poses_file) if poses_file else next(
        (p for p in (d / "poses.txt", d.parent.parent / "poses" / f"{d.name}.txt", d / "poses" / f"{d.name}.txt")
         if p.is_file()), None)
    if pf is None or not pf.is_file():
        raise LogFormatError(f"{d}: no poses file (poses/{d.name}.txt); give it with --poses")
    c = _calib_file(d / "calib.txt")
    if "Tr" not in c or c["Tr"].size != 12:
        raise LogFormatError(f"{d / 'calib.txt'}: no Tr (12 values: velodyne -> cam0)")
    Tr = np.vstack([c["Tr"].reshape(3, 4), [0, 0, 0, 1]])
    P = _table(pf, 2)
    if P.shape[1] != 12:
        raise LogFormatError(f"{pf}: {P.shape[1]} values per line, KITTI poses have 12 (3x4)")
    times = _table(d / "times.txt", 1)
    bins = natural_sorted((d / "velodyne").glob("*.bin"))
    if len(P) < len(bins) or len(times) < len(bins):
        raise LogFormatError(f"{d}: {len(bins)} scans but {len(P)} poses and {len(times)} times")
    rows = kitti_rows(bins, min(len(P), len(times)), f"{pf} or times.txt")   # by each file's number
    bad = first_bad_time(times)
    if bad is not None:
        raise LogFormatError(f"{d / 'times.txt'}:{bad + 1}: {times[bad]} is not a time (finite, 0 to {MAX_STAMP_S:g} s)")
    if not np.isfinite(P).all():
        raise LogFormatError(f"{pf}: a pose is not finite")
    Tr_inv = _inverse(Tr, d / "calib.txt")
    loader = FileLoader(read_bin)
    out = []
    for i, b in zip(rows, bins):
        cam = np.vstack([P[i].reshape(3, 4), [0, 0, 0, 1]])
        # velo_0 <- cam_0 <- cam_i <- velo_i: the world is the first LiDAR frame (REP 103)
        out.append(SensorFrame(int(round(times[i] * 1e9)), None, Tr_inv @ cam @ Tr, None, str(b), loader, b))
    return out
