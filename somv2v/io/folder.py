"""Point-cloud folders: one file per sweep (PCD via pypcd4, PLY via plyfile, .txt/.csv columns x y z ...,
KITTI-style .bin) and a pose file.

The pose file (`poses.csv` in the folder, or --poses FILE) is a table with a header line,
comma- or space-separated. Columns, by name:
  x, y, z                       sensor position in the world (m)             required
  yaw [, roll, pitch]  (rad)  or  qx, qy, qz, qw                             one of them
  t (s) or stamp_ns             capture time; without it, row i is at i / rate_in
  file                          the sweep's file name; without it, row i is the i-th file in name order
                                (digits as numbers: 2.pcd before 10.pcd), and there must be one row a file
  vx, vy, vz                    world-frame velocity (m/s); without it, differentiated
Other columns are warned about and not used; a time-like one (timestamp, time, ...) without t or stamp_ns
stops the import, as its unit cannot be told from its name.
With frame="ned" (AirSim / SynthSoM: NED world, FRD sensor, 20 Hz) the poses, velocities
and points are converted to REP 103 here, at the edge (somv2v.io.frames).
"""
from __future__ import annotations

import csv
import logging
from pathlib import Path

import numpy as np

from .errors import MAX_STAMP_S, LogFormatError, first_bad_time, need, read_text
from .frames import frd_points_to_flu, ned_pose_to_enu, ned_vector_to_enu, pose_matrix
from .kitti import read_bin
from .sequence import natural_sorted
from .timeline import FileLoader, SensorFrame

EXTENSIONS = (".pcd", ".ply", ".txt", ".xyz", ".bin")
KNOWN_COLUMNS = ("x", "y", "z", "yaw", "roll", "pitch", "qx", "qy", "qz", "qw", "t", "stamp_ns", "file", "vx", "vy", "vz")
TIME_ALIASES = ("time", "timestamp", "timestamps", "stamp", "sec", "secs", "seconds", "ts", "time_s", "t_s", "nsec",
                "ns", "time_ns", "timestamp_ns", "timestamp_s", "stamp_s", "unix_time", "epoch")
POSE_NAMES = ("poses.csv", "poses.txt", "pose.csv")
log = logging.getLogger("somv2v.io")


def read_cloud(path) -> np.ndarray:
    p = Path(path)
    ext = p.suffix.lower()
    try:
        if ext == ".pcd":
            pc = need("pypcd4", "PCD import").PointCloud.from_path(p)
            if not {"x", "y", "z"} <= set(pc.fields):
                raise LogFormatError(f"{p}: no x/y/z fields (fields: {', '.join(pc.fields)})")
            pts = pc.numpy(("x", "y", "z"))
        elif ext == ".ply":
            ply = need("plyfile", "PLY import").PlyData.read(str(p))
            if "vertex" not in ply or not {"x", "y", "z"} <= set(ply["vertex"].data.dtype.names):
                raise LogFormatError(f"{p}: no vertex element with x, y, z")
            v = ply["vertex"].data
            pts = np.c_[v["x"], v["y"], v["z"]]
        elif ext == ".bin":
            return read_bin(p)
        elif ext in (".txt", ".xyz"):
            a = np.loadtxt(p, ndmin=2, delimiter="," if "," in p.open().readline() else None)
            if a.shape[1] < 3:
                raise LogFormatError(f"{p}: {a.shape[1]} columns; need x y z first")
            pts = a[:, :3]
        else:
            raise LogFormatError(f"{p}: unsupported point-cloud file (use {', '.join(EXTENSIONS)})")
    except LogFormatError:
        raise
    except Exception as exc:
        raise LogFormatError(f"{p}: unreadable point cloud ({type(exc).__name__}: {exc})") from None
    pts = np.asarray(pts, np.float32)
    return np.ascontiguousarray(pts[np.isfinite(pts).all(1)])


def read_pose_table(path) -> dict[str, np.ndarray | list]:
    p = Path(path)
    text = read_text(p).splitlines()
    if not text:
        raise LogFormatError(f"{p}: empty pose file")
    delim = "," if "," in text[0] else None
    head = [h.strip() for h in (text[0].split(delim) if delim else text[0].split())]
    rows = list(csv.reader(text[1:], delimiter=delim or " ", skipinitialspace=True)) if delim else \
        [ln.split() for ln in text[1:]]
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    unknown = [h for h in head if h not in KNOWN_COLUMNS]
    # the usual names only: `exposure_time` or `lifetime` are other quantities (review, 22nd session)
    timelike = [h for h in unknown if h.lower() in TIME_ALIASES]
    if timelike and not {"t", "stamp_ns"} & set(head):
        # a `timestamp` column was dropped without a word and the sweeps put at 10 Hz (a logs probe, 22nd
        # session); its unit cannot be told from its name, so it is not guessed
        raise LogFormatError(f"{p}: column {timelike[0]!r} looks like a time, but the time columns are `t` (seconds) "
                             f"or `stamp_ns` (integer nanoseconds): rename it to the one its unit is")
    if unknown:
        log.warning("%s: column(s) %s not used (known: %s)", p, ", ".join(unknown), ", ".join(KNOWN_COLUMNS))
    cols: dict = {}
    for j, h in enumerate(head):
        vals = [r[j].strip() if j < len(r) else "" for r in rows]
        if h == "file":
            cols[h] = vals
        elif h == "stamp_ns" and all(v.lstrip("-").isascii() and v.lstrip("-").isdigit() for v in vals) and \
                all(-2**63 <= int(v) < 2**63 for v in vals):
            cols[h] = np.array([int(v) for v in vals], np.int64)   # exact: float64 rounds epoch ns by ~256 ns
        else:
            try:
                cols[h] = np.array([float(v) for v in vals])
            except ValueError:
                raise LogFormatError(f"{p}: column {h!r} has a value that is not a number") from None
    need_cols = {"x", "y", "z"} - set(cols)
    if need_cols:
        raise LogFormatError(f"{p}: no column {', '.join(sorted(need_cols))} (header: {', '.join(head)})")
    if "yaw" not in cols and not {"qx", "qy", "qz", "qw"} <= set(cols):
        raise LogFormatError(f"{p}: no orientation: give yaw [roll pitch] or qx qy qz qw columns")
    return cols


def read_folder(folder, poses=None, frame: str = "rep103", rate_in_hz: float | None = None) -> list[SensorFrame]:
    d = Path(folder)
    if not d.is_dir():
        raise LogFormatError(f"{d}: no such folder")
    if frame not in ("rep103", "ned"):
        raise LogFormatError(f"frame {frame!r}: use rep103 or ned")
    files = natural_sorted(f for f in d.iterdir() if f.suffix.lower() in EXTENSIONS and f.name not in POSE_NAMES)
    if not files:
        raise LogFormatError(f"{d}: no point-cloud files ({', '.join(EXTENSIONS)})")
    pf = Path(poses) if poses else next((d / n for n in POSE_NAMES if (d / n).is_file()), None)
    if pf is None or not pf.is_file():
        raise LogFormatError(f"{d}: no pose file ({' / '.join(POSE_NAMES)}); give one with --poses")
    cols = read_pose_table(pf)
    n = len(cols["x"])
    if "file" in cols:
        index = {name: i for i, name in enumerate(cols["file"])}
        missing = [f.name for f in files if f.name not in index]
        if missing:
            raise LogFormatError(f"{pf}: no pose for {missing[0]}" + (f" and {len(missing) - 1} more" if len(missing) > 1 else ""))
        rows = [index[f.name] for f in files]
    else:
        if n != len(files):
            # more rows than files was taken: with one file missing, every later sweep got its neighbour's pose
            raise LogFormatError(f"{pf}: {n} poses for {len(files)} point-cloud files ("
                                 f"{'a missing pose' if n < len(files) else 'a missing file?'}); without a `file` "
                                 f"column row i pairs with the i-th file, so add one to name each row's file")
        rows = list(range(len(files)))
    if "stamp_ns" in cols or "t" in cols:
        key = "stamp_ns" if "stamp_ns" in cols else "t"
        bad = first_bad_time(np.asarray(cols[key], float) / (1e9 if key == "stamp_ns" else 1.0))
        if bad is not None:
            raise LogFormatError(f"{pf}: row {bad + 1}: {key} = {cols[key][bad]} is not a time "
                                 f"(finite, 0 to {MAX_STAMP_S:g} s)")
        stamps = (cols[key].astype(np.int64) if key == "stamp_ns" else np.round(cols["t"] * 1e9).astype(np.int64))
    else:
        rate = rate_in_hz or (20.0 if frame == "ned" else 10.0)
        stamps = np.round(np.arange(n) * 1e9 / rate).astype(np.int64)
    has_v = {"vx", "vy", "vz"} <= set(cols)
    # the points are read only for the sweeps kept on the frame clock (and converted at the edge)
    loader = FileLoader((lambda f: frd_points_to_flu(read_cloud(f))) if frame == "ned" else read_cloud)
    out = []
    for f, i in zip(files, rows):
        t = (cols["x"][i], cols["y"][i], cols["z"][i])
        if "yaw" in cols:
            T = pose_matrix(t, rpy=(cols.get("roll", np.zeros(n))[i], cols.get("pitch", np.zeros(n))[i], cols["yaw"][i]))
        else:
            try:
                T = pose_matrix(t, (cols["qx"][i], cols["qy"][i], cols["qz"][i], cols["qw"][i]))
            except ValueError as exc:
                raise LogFormatError(f"{pf}: row {i + 1}: {exc}") from None
        vel = np.array([cols["vx"][i], cols["vy"][i], cols["vz"][i]]) if has_v else None
        if frame == "ned":
            T = ned_pose_to_enu(T)
            vel = ned_vector_to_enu(vel) if vel is not None else None
        out.append(SensorFrame(int(stamps[i]), None, T, vel, str(f), loader, f))
    return out
