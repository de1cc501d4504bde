"""`somv2v bag import`: logged LiDAR (ROS 1/2 bags, KITTI, point-cloud folders, Velodyne PCAP) ->
a somv2v MCAP bag of LidarScans on /<Vehicle>/lidar that `replay` and every tool take.

The formats are read by somv2v.io (no transport there); this module picks the reader,
aligns the vehicles on the frame clock and writes the bag atomically: into a temporary
file beside the output, renamed over it only once complete, so a failed import leaves
no half-written bag (and an older bag of that name untouched).
"""
from __future__ import annotations

import logging
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import msgs
from somv2v.io.errors import LogFormatError

log = logging.getLogger("somv2v.io")
FORMATS = ("auto", "ros", "kitti-raw", "kitti-odometry", "folder", "pcap")


@dataclass
class ImportOptions:
    format: str = "auto"
    topic_map: str | dict | None = None    # ROS: /cloud=Vehicle,...
    odom_map: str | dict | None = None     # ROS: /odom=Vehicle,...
    world_frame: str | None = None         # ROS /tf: the world frame (default: the root of the tree)
    mount: str | None = None               # x,y,z,yaw or x,y,z,roll,pitch,yaw: body -> sensor
    poses: str | None = None               # folder / pcap / kitti-odometry pose file
    fixed_pose: str | None = None          # pcap: X,Y,Z,YAW
    frame: str = "rep103"                  # folder: rep103 or ned (AirSim / SynthSoM)
    rate_in_hz: float | None = None        # folder without a time column
    velodyne_model: str = "VLP16"
    rate_hz: float = 10.0                  # the frame clock of the output
    max_skew_ms: float = 25.0              # a vehicle's frame may be this far from the tick
    origin: str | None = None              # none | first | X,Y,Z
    sensor_height_m: float = 1.75
    compression: str = "none"             # LiDAR floats hardly compress (zstd: -10 % size, +50 % CPU)


def _vector(text, name, sizes):
    try:
        v = np.array([float(x) for x in str(text).split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.size not in sizes or not np.isfinite(v).all():
        raise LogFormatError(f"{name} {text!r}: give {' or '.join(str(s) for s in sizes)} comma-separated numbers")
    return v


def mount_matrix(text):
    from somv2v.io.frames import pose_matrix
    if not text:
        return None
    v = _vector(text, "--mount", (3, 4, 6))
    rpy = (0, 0, 0) if v.size == 3 else (0, 0, v[3]) if v.size == 4 else v[3:6]
    return pose_matrix(v[:3], rpy=rpy)


def detect_format(path: Path) -> str:
    if path.suffix == ".bag" or (path.is_dir() and (path / "metadata.yaml").is_file()):
        return "ros"
    if path.is_file():
        with open(path, "rb") as f:
            if f.read(13) == b"#ROSBAG V2.0\n":
                return "ros"
    if path.suffix in (".db3", ".mcap") and path.is_file() and (path.parent / "metadata.yaml").is_file():
        return "ros"
    if path.suffix in (".pcap", ".pcapng"):
        return "pcap"
    if path.is_dir() and (path / "velodyne_points").is_dir():
        return "kitti-raw"
    if path.is_dir() and (path / "velodyne").is_dir() and (path / "calib.txt").is_file():
        return "kitti-odometry"
    if path.is_dir():
        return "folder"
    if not path.exists():
        raise LogFormatError(f"{path}: no such file or folder")
    if path.suffix in (".mcap", ".db3"):
        # "unsupported input" for a ROS 2 bag's storage file given alone (a logs probe, 22nd session)
        raise LogFormatError(f"{path}: a {path.suffix} file without the metadata.yaml of its ROS 2 bag folder: give "
                             f"the folder (`ros2 bag reindex FOLDER` rebuilds a lost metadata.yaml); a somv2v bag "
                             f"needs no import (`somv2v bag play` / `bag info`)")
    raise LogFormatError(f"{path}: unsupported input (a ROS bag, KITTI sequence, point-cloud folder or .pcap)")


def _split_source(text: str, default_vehicle: str):
    """(path, vehicle, given): PATH=Vehicle names the vehicle of a per-sensor source, or of a ROS bag that one
    vehicle recorded; a ROS bag without it maps its topics to vehicles with --map."""
    if "=" in text and not Path(text).exists():
        path, vehicle = text.rsplit("=", 1)
        return Path(path), vehicle, True
    return Path(text), default_vehicle, False


def read_sources(sources: list[str], opt: ImportOptions) -> dict:
    """{vehicle: [SensorFrame]} from every source."""
    from somv2v.io import folder, kitti, pcap, rosbag
    if not sources:
        raise LogFormatError("bag import: no input given")
    if opt.format not in FORMATS:
        raise LogFormatError(f"format {opt.format!r}: use one of {', '.join(FORMATS)}")
    mount = mount_matrix(opt.mount)
    per_vehicle: dict = {}
    ros_worlds: dict = {}   # bag -> {vehicle: its world frame}
    for k, src in enumerate(sources):
        path, vehicle, given = _split_source(src, f"Car{k + 1}")
        fmt = detect_format(path) if opt.format == "auto" else opt.format
        if not path.exists():
            raise LogFormatError(f"{path}: no such file or folder")
        if fmt == "ros":
            bag = path.parent if path.is_file() and path.suffix in (".db3", ".mcap") else path
            maps = rosbag.vehicle_maps(opt.topic_map, opt.odom_map, vehicle) if given else \
                (opt.topic_map, opt.odom_map)
            got = rosbag.read(bag, *maps, opt.world_frame, mount, worlds=ros_worlds.setdefault(str(bag), {}))
        else:
            if fmt == "kitti-raw":
                fr = kitti.read_raw(path)
            elif fmt == "kitti-odometry":
                fr = kitti.read_odometry(path, opt.poses)
            elif fmt == "folder":
                fr = folder.read_folder(path, opt.poses, opt.frame, opt.rate_in_hz)
            else:
                fixed = None
                if opt.fixed_pose:
                    from somv2v.io.frames import yaw_pose
                    fixed = yaw_pose(*_vector(opt.fixed_pose, "--pose", (4,)))
                fr = pcap.read(path, opt.velodyne_model, opt.poses, fixed, mount)
            if mount is not None and fmt != "pcap":
                for f in fr:
                    f.pose = f.pose @ mount
            got = {vehicle: fr}
        for v, fr in got.items():
            if v in per_vehicle:
                raise LogFormatError(f"vehicle {v} comes from two inputs")
            per_vehicle[v] = fr
    if len(ros_worlds) > 1:
        # each bag was checked alone: two per-vehicle bags in car1/odom and car2/odom were overlaid (the re-read)
        every = {v: w for ws in ros_worlds.values() for v, w in ws.items()}
        rosbag.one_world(f"{len(ros_worlds)} bags", every)
        log.warning(
            "%d bags: their vehicles' poses in %s are taken as one world; the bags' frames of that name must share "
            "one origin (a per-robot odom frame does not)", len(ros_worlds),
            ", ".join(sorted({repr(w) for w in every.values() if w})) or "unnamed frames")
    return per_vehicle


def import_log(sources: list[str], output, opt: ImportOptions | None = None) -> dict:
    """Write the bag; return counts and timings."""
    from somv2v.io.scans import parse_origin, records
    from somv2v.io.timeline import align

    from .bag import BagWriter, check_output_file, finish_output
    opt = opt or ImportOptions()
    check_output_file(output, "-o")
    t0 = time.perf_counter()
    origin = parse_origin(opt.origin)
    per_vehicle = read_sources(sources, opt)
    from somv2v.world.scenario import valid_vehicle_name
    bad = [v for v in per_vehicle if not valid_vehicle_name(v)]
    if bad:   # the scenario parser's rule: `car-a` would make the link name `car-a-car-b` ambiguous
        raise LogFormatError(f"vehicle name {bad[0]!r}: letters, digits and _ only (it names the topic /<vehicle>/lidar "
                             f"and links <tx>-<rx>)")
    t_read = time.perf_counter()
    aligned = align(per_vehicle, opt.rate_hz, opt.max_skew_ms / 1e3)
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent)
    os.close(fd)
    n = empty = 0
    try:
        with BagWriter(tmp, compression=opt.compression) as w:
            for r in records(aligned, origin, opt.sensor_height_m):
                empty += len(r.points) == 0   # kept (the tick happened), but told: a dead sensor looks like this
                m = msgs.LidarScan(msgs.Header(r.stamp_ns, r.seq, r.vehicle, 0), r.vehicle, r.seq + 1, r.pose,
                                   r.velocity, r.points)
                w.write_message(f"/{r.vehicle}/lidar", m)
                n += 1
        finish_output(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    span = (aligned.stamps_ns[-1] - aligned.stamps_ns[0]) / 1e9 + 1.0 / opt.rate_hz
    return {"scans": n, "empty_scans": empty, "frames": len(aligned.stamps_ns), "dropped_ticks": aligned.dropped,
            "crowded_ticks": dict(aligned.crowded), "unused_sweeps": dict(aligned.unused),
            "vehicles": sorted(aligned.frames), "log_seconds": span,
            "read_s": t_read - t0, "total_s": time.perf_counter() - t0}
