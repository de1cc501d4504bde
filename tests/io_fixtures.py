"""Fixtures in the formats' own layouts, written with the formats' own libraries from simulated scans.

`simulated(vehicles, frames)` gives somv2v's native scans; each writer turns them into
one format: rosbags writers (ROS 1 .bag, ROS 2 sqlite3 and mcap), the KITTI raw and
odometry file layouts, a PCD folder (pypcd4), an AirSim/SynthSoM NED folder at 20 Hz.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from somv2v.io.frames import FRD_TO_FLU, NED_TO_ENU, yaw_pose

_CACHE = {}


def simulated(vehicles=("Car1", "Car2"), frames=6, vtd="high", first=1):
    """{vehicle: [somv2v.world.lidar.LidarScan]} of `frames` snapshots (cached per process)."""
    key = (tuple(vehicles), frames, vtd, first)
    if key not in _CACHE:
        from nodes.lidar_sim import Sim
        sim = Sim(None, vtd, list(vehicles))
        out = {v: [] for v in vehicles}
        for snap in range(first, first + frames):
            for s in sim.scans(snap):
                out[s.vehicle].append(s)
        _CACHE[key] = out
    return _CACHE[key]


# ---- ROS ---------------------------------------------------------------------------------------------

# a driver-like layout: x y z, 4 bytes padding, intensity, ring, time, padding to 32 (velodyne_pointcloud)
VELODYNE_LAYOUT = {"names": ["x", "y", "z", "intensity", "ring", "time"],
                   "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"], "offsets": [0, 4, 8, 16, 20, 24],
                   "itemsize": 32}
# another one: intensity first, x y z as float32 but big-endian and spread out
ODD_LAYOUT = {"names": ["intensity", "x", "y", "z"], "formats": [">u1", ">f4", ">f4", ">f4"],
              "offsets": [0, 4, 12, 20], "itemsize": 28}
# a range image's layout: no z (an unknown layout for somv2v)
NO_Z_LAYOUT = {"names": ["x", "y", "range"], "formats": ["<f4", "<f4", "<f4"], "offsets": [0, 4, 8], "itemsize": 12}
_DT = {"<f4": 7, ">f4": 7, "<u2": 4, ">u1": 2, "<f8": 8}


def cloud_msg(ts, scan, frame_id, layout=VELODYNE_LAYOUT, ros1=False):
    dt = np.dtype(layout)
    rec = np.zeros(len(scan.points), dt)
    for i, c in enumerate("xyz"):
        if c in dt.names:
            rec[c] = scan.points[:, i]
    if "ring" in dt.names:
        rec["ring"] = scan.ring
    PointField = ts.types["sensor_msgs/msg/PointField"]
    fields = [PointField(name=n, offset=o, datatype=_DT[f], count=1)
              for n, f, o in zip(layout["names"], layout["formats"], layout["offsets"])]
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=_header(ts, scan.stamp_ns, frame_id, ros1), height=1, width=len(rec), fields=fields,
        is_bigendian=layout is ODD_LAYOUT, point_step=dt.itemsize, row_step=dt.itemsize * len(rec),
        data=np.frombuffer(rec.tobytes(), np.uint8), is_dense=True)


def _time(ts, ns):
    return ts.types["builtin_interfaces/msg/Time"](sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _header(ts, ns, frame_id, ros1):
    H = ts.types["std_msgs/msg/Header"]
    return H(seq=0, stamp=_time(ts, ns), frame_id=frame_id) if ros1 else H(stamp=_time(ts, ns), frame_id=frame_id)


def _quat(ts, R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return ts.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _vec(ts, v, name="geometry_msgs/msg/Vector3"):
    return ts.types[name](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def odom_msg(ts, scan, child, mount, ros1=False, frame="map", twist_scale=1.0):
    """Odometry of the body (sensor pose @ inv(mount)) in ``frame``, twist in the body frame (times twist_scale)."""
    T = yaw_pose(*scan.pose) @ np.linalg.inv(mount)
    g = ts.types
    pose = g["geometry_msgs/msg/Pose"](position=_vec(ts, T[:3, 3], "geometry_msgs/msg/Point"), orientation=_quat(ts, T[:3, :3]))
    twist = g["geometry_msgs/msg/Twist"](linear=_vec(ts, twist_scale * (T[:3, :3].T @ scan.velocity)),
                                         angular=_vec(ts, [0, 0, 0]))
    return g["nav_msgs/msg/Odometry"](
        header=_header(ts, scan.stamp_ns, frame, ros1), child_frame_id=child,
        pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=g["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def tf_msg(ts, stamp_ns, parent, child, T, ros1=False):
    g = ts.types
    tr = g["geometry_msgs/msg/Transform"](translation=_vec(ts, T[:3, 3]), rotation=_quat(ts, T[:3, :3]))
    return g["tf2_msgs/msg/TFMessage"](transforms=[g["geometry_msgs/msg/TransformStamped"](
        header=_header(ts, stamp_ns, parent, ros1), child_frame_id=child, transform=tr)])


MOUNT = np.array([[1, 0, 0, 0.3], [0, 1, 0, 0.0], [0, 0, 1, 1.2], [0, 0, 0, 1.0]])  # body -> lidar


def write_rosbag(path, scans, version=2, storage="sqlite3", poses="odom", layout=VELODYNE_LAYOUT, zero_quat_at=None,
                 poses_from=0, odom_mount_on_tf=False, root_once_on_tf=False, world="map", twist_scale=1.0):
    """A ROS bag of /<v>/points (+ /<v>/odom or /tf with a static base->lidar on /tf_static); the poses of the
    first ``poses_from`` sweeps are left out (a localisation that starts after the LiDAR). ``odom_mount_on_tf``:
    with odom poses, the base->lidar mount on /tf_static too (a real robot's bag); ``root_once_on_tf``: with tf
    poses, an identity world->map edge published once, on /tf (not /tf_static). ``world``: the frame the poses
    are in (the Odometry's header, the root of /tf), formatted with {v}, the vehicle; ``twist_scale`` scales
    the Odometry's twist (0: a localiser that publishes none)."""
    from rosbags.typesys import Stores, get_typestore
    ros1 = version == 1
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:   # rosbags' noetic store leaves tf2_msgs out
        from rosbags.typesys import get_types_from_msg
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer
        w = Writer(Path(path))
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        w = Writer(Path(path), version=9,
                   storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    T_cloud = "sensor_msgs/msg/PointCloud2"
    with w:
        conns = {}

        def put(topic, msgtype, msg, t):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], t, ser(msg, msgtype))
        if poses == "tf" and root_once_on_tf:
            put("/tf", "tf2_msgs/msg/TFMessage", tf_msg(ts, int(next(iter(scans.values()))[0].stamp_ns), "world",
                                                         "map", np.eye(4), ros1), 1)
        if poses == "tf" or odom_mount_on_tf:
            for v in scans:
                put("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(ts, 0, f"{v}/base_link", f"{v}/lidar", MOUNT, ros1), 1)
        n = len(next(iter(scans.values())))
        for k in range(n):
            for v, ss in scans.items():
                s = ss[k]
                t = int(s.stamp_ns) + 1
                if k < poses_from:
                    pass
                elif poses == "odom":
                    om = odom_msg(ts, s, f"{v}/base_link", MOUNT, ros1, world.format(v=v), twist_scale)
                    if k == zero_quat_at:   # a broken pose: not a rotation
                        q = om.pose.pose.orientation
                        q.x = q.y = q.z = q.w = 0.0
                    put(f"/{v}/odom", "nav_msgs/msg/Odometry", om, t)
                else:
                    body = yaw_pose(*s.pose) @ np.linalg.inv(MOUNT)
                    put("/tf", "tf2_msgs/msg/TFMessage",
                        tf_msg(ts, s.stamp_ns, world.format(v=v), f"{v}/base_link", body, ros1), t)
                put(f"/{v}/points", T_cloud, cloud_msg(ts, s, f"{v}/lidar", layout, ros1), t)
    return Path(path)


# ---- KITTI -------------------------------------------------------------------------------------------

def _kitti_stamp(ns):
    from datetime import datetime, timedelta
    t = datetime(2011, 9, 26, 13, 2, 25) + timedelta(microseconds=ns // 1000)
    return t.strftime("%Y-%m-%d %H:%M:%S.") + f"{ns % 1_000_000_000:09d}"


def write_bin(path, points):
    a = np.zeros((len(points), 4), np.float32)
    a[:, :3] = points
    a[:, 3] = 0.5
    a.tofile(path)


def write_kitti_odometry(root, scans_one):
    """sequences/00/{velodyne/*.bin, times.txt, calib.txt} + poses/00.txt, poses in cam0 of the first frame."""
    seq = Path(root) / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    (Path(root) / "poses").mkdir()
    # KITTI's Tr: velodyne -> cam0 (x right, y down, z forward), with a small offset
    Tr = np.array([[0, -1, 0, -0.02], [0, 0, -1, -0.06], [1, 0, 0, -0.27], [0, 0, 0, 1.0]])
    P0 = "P0: " + " ".join(["7.1e+02", "0", "6.0e+02", "0", "0", "7.1e+02", "1.8e+02", "0", "0", "0", "1", "0"])
    (seq / "calib.txt").write_text(P0 + "\nTr: " + " ".join(f"{x:.12e}" for x in Tr[:3].ravel()) + "\n")
    W0 = yaw_pose(*scans_one[0].pose)
    lines, times = [], []
    for i, s in enumerate(scans_one):
        write_bin(seq / "velodyne" / f"{i:06d}.bin", s.points)
        velo_rel = np.linalg.inv(W0) @ yaw_pose(*s.pose)     # LiDAR pose in the first LiDAR frame
        cam = Tr @ velo_rel @ np.linalg.inv(Tr)
        lines.append(" ".join(f"{x:.12e}" for x in cam[:3].ravel()))
        times.append(f"{s.stamp_ns / 1e9:.6e}")
    (Path(root) / "poses" / "00.txt").write_text("\n".join(lines) + "\n")
    (seq / "times.txt").write_text("\n".join(times) + "\n")
    return seq, W0


def write_kitti_raw(root, scans_one):
    """A raw drive: velodyne_points + oxts (lat/lon from the devkit's Mercator inverse), no IMU calib."""
    from somv2v.io.kitti import EARTH_RADIUS_M
    d = Path(root) / "2011_09_26_drive_0001_sync"
    for sub in ("velodyne_points/data", "oxts/data"):
        (d / sub).mkdir(parents=True)
    lat0, lon0 = 49.0, 8.4   # Karlsruhe: the first pose is there, the others relative to it
    scale = np.cos(np.radians(lat0))
    x0, y0 = scans_one[0].pose[:2]
    my0 = scale * EARTH_RADIUS_M * np.log(np.tan(np.radians(90.0 + lat0) / 2.0))
    stamps = []
    for i, s in enumerate(scans_one):
        write_bin(d / "velodyne_points" / "data" / f"{i:010d}.bin", s.points)
        x, y, z, yaw = s.pose
        lon = lon0 + np.degrees((x - x0) / (scale * EARTH_RADIUS_M))
        lat = 2 * np.degrees(np.arctan(np.exp((y - y0 + my0) / (scale * EARTH_RADIUS_M)))) - 90.0
        c, sn = np.cos(yaw), np.sin(yaw)
        vf, vl = c * s.velocity[0] + sn * s.velocity[1], -sn * s.velocity[0] + c * s.velocity[1]
        row = [lat, lon, z, 0.0, 0.0, yaw, 0, 0, vf, vl, s.velocity[2]] + [0.0] * 19
        (d / "oxts" / "data" / f"{i:010d}.txt").write_text(" ".join(repr(float(v)) for v in row) + "\n")
        stamps.append(_kitti_stamp(int(s.stamp_ns)))
    for sub in ("velodyne_points", "oxts"):
        (d / sub / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    return d


# ---- point-cloud folders -------------------------------------------------------------------------------

def write_pcd_folder(folder, scans_one):
    from pypcd4 import PointCloud
    d = Path(folder)
    d.mkdir(parents=True)
    rows = ["file,t,x,y,z,qx,qy,qz,qw,vx,vy,vz"]
    for i, s in enumerate(scans_one):
        name = f"{i:05d}.pcd"
        PointCloud.from_xyzi_points(np.c_[s.points, np.full(len(s.points), 0.5, np.float32)]).save(d / name)
        q = Rotation.from_euler("z", s.pose[3]).as_quat()
        rows.append(",".join([name, repr(s.stamp_ns / 1e9)] + [repr(float(v)) for v in
                                                              (*s.pose[:3], *q, *s.velocity)]))
    (d / "poses.csv").write_text("\n".join(rows) + "\n")
    return d


def write_ned_folder(folder, scans_one, ext=".ply"):
    """AirSim / SynthSoM style: NED world, FRD sensor, 20 Hz (a sweep between every two of somv2v's), no times."""
    from plyfile import PlyData, PlyElement
    d = Path(folder)
    d.mkdir(parents=True)
    rows = ["x y z roll pitch yaw vx vy vz"]
    k = 0
    for i, s in enumerate(scans_one):
        for half in (0, 1):
            if half and i == len(scans_one) - 1:
                break
            T = yaw_pose(*s.pose)
            if half:  # the 20 Hz in-between sweep: halfway pose, the points moved a little
                T[:3, 3] += s.velocity * 0.05
            T_ned = np.eye(4)
            T_ned[:3, :3] = NED_TO_ENU.T @ T[:3, :3] @ FRD_TO_FLU
            T_ned[:3, 3] = NED_TO_ENU.T @ T[:3, 3]
            pts = (s.points * np.array([1, -1, -1], np.float32)) + (np.float32(0.1) if half else np.float32(0))
            v = np.zeros(len(pts), [("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
            v["x"], v["y"], v["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
            PlyData([PlyElement.describe(v, "vertex")]).write(str(d / f"{k:05d}{ext}"))
            rpy = Rotation.from_matrix(T_ned[:3, :3]).as_euler("xyz")
            vel = NED_TO_ENU.T @ s.velocity
            rows.append(" ".join(repr(float(x)) for x in (*T_ned[:3, 3], *rpy, *vel)))
            k += 1
    (d / "poses.txt").write_text("\n".join(rows) + "\n")
    return d


# ---- Velodyne PCAP ------------------------------------------------------------------------------------

VLP16_ELEVATIONS_DEG = [-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15]


def write_vlp16_pcap(path, revolutions=3.5, rpm=600.0, range_m=10.0, t0_s=1_700_000_000.0):
    """A VLP-16 capture (UDP port 2368, strongest return) of a sensor inside a round wall of range_m,
    packet by packet as the sensor sends them: 12 blocks x 2 firings x 16 lasers, 2 mm range units."""
    import struct

    import dpkt
    firing_s = 55.296e-6                      # one 16-laser firing sequence
    per_packet_s = 24 * firing_s
    deg_per_s = rpm / 60.0 * 360.0
    n_packets = int(revolutions * 60.0 / rpm / per_packet_s)
    dist = int(round(range_m / 0.002))
    with open(path, "wb") as f:
        w = dpkt.pcap.Writer(f)
        for k in range(n_packets):
            t = k * per_packet_s
            body = b""
            for b in range(12):
                az = (t + 2 * b * firing_s) * deg_per_s % 360.0
                body += struct.pack("<HH", 0xEEFF, int(round(az * 100)) % 36000)
                body += struct.pack("<HB", dist, 100) * 32
            body += struct.pack("<IBB", int(round((t0_s + t) * 1e6)) % 3_600_000_000, 0x37, 0x22)
            udp = dpkt.udp.UDP(sport=2368, dport=2368, data=body)
            udp.ulen = len(udp)
            ip = dpkt.ip.IP(src=bytes([192, 168, 1, 201]), dst=bytes([255, 255, 255, 255]), p=dpkt.ip.IP_PROTO_UDP,
                            data=udp)
            ip.len = len(ip)
            eth = dpkt.ethernet.Ethernet(src=b"\x60\x76\x88\x00\x00\x01", dst=b"\xff" * 6,
                                         type=dpkt.ethernet.ETH_TYPE_IP, data=ip)
            w.writepkt(bytes(eth), ts=t0_s + t)
    return path
