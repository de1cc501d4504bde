"""somv2v messages -> a ROS 2 bag (rosbags writer): what ROS 2 tools can open.

  /<vehicle>/points          sensor_msgs/msg/PointCloud2 (float32 x, y, z; frame <vehicle>)
  /<vehicle>/odom            nav_msgs/msg/Odometry (world -> <vehicle>, twist in <vehicle>)
  /tf                        tf2_msgs/msg/TFMessage (world -> <vehicle>)
  /links/<link>/density, /links/<link>/scatterers   somv2v_msgs/msg/ScattererMap
  /links/<link>/channel      somv2v_msgs/msg/ChannelState
The somv2v_msgs definitions (msgs/ros2/somv2v_msgs/msg/*.msg) are registered with rosbags and
embedded in the bag. The bag re-imports with `somv2v bag import --map /Car1/points=Car1,...`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import LogFormatError, need
from .pointcloud2 import pack_xyz

import msgs as _msgs

MSG_DIR = Path(_msgs.__file__).resolve().parent / "ros2" / "somv2v_msgs" / "msg"   # package data of msgs
CUSTOM = ("Source", "ChannelState", "ScattererMap")


def typestore():
    """ROS 2 Humble's types plus somv2v_msgs."""
    need("rosbags", "ROS 2 export")
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name in CUSTOM:
        types.update(get_types_from_msg((MSG_DIR / f"{name}.msg").read_text(), f"somv2v_msgs/msg/{name}"))
    ts.register(types)
    return ts


def msgdef(name: str) -> str:
    return (MSG_DIR / f"{name}.msg").read_text()


# builtin_interfaces/Time: int32 sec (to January 2038), uint32 nanosec
ROS2_MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999
UINT32_MAX = 2**32 - 1


def ros2_problem(topic, m) -> str | None:
    """Why a somv2v message cannot be written as its ROS 2 type, or None: a header stamp past int32 seconds,
    an n_valid outside uint32 or a cluster id outside int32 (somv2v_msgs/msg/*.msg). The wire's ints are int64;
    rosbags' serializer stopped the export with a struct.error traceback on them (a view review)."""
    stamp = m.header.stamp_ns
    if not 0 <= stamp <= ROS2_MAX_STAMP_NS:
        return f"stamp {stamp} ns is past what ROS 2's builtin_interfaces/Time holds (int32 seconds, to 2038)"
    kind = type(m).__name__
    for src in getattr(m, "sources", ()):   # Source.msg's seq is uint32; it was masked to its low bits (a review)
        if not 0 <= src.seq <= UINT32_MAX:
            return f"a source seq {src.seq} outside uint32"
    if kind == "ScattererMap":
        if not 0 <= m.n_valid <= UINT32_MAX:
            return f"n_valid {m.n_valid} outside uint32"
        cl = np.asarray(m.scatterer_cluster, np.int64)
        if cl.size and (cl.min() < -2**31 or cl.max() > 2**31 - 1):
            return "a scatterer cluster id outside int32"
    return None


class Ros2Converter:
    def __init__(self, ts):
        self.ts, self.t = ts, ts.types

    def _time(self, ns):
        return self.t["builtin_interfaces/msg/Time"](sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))

    def _header(self, ns, frame):
        return self.t["std_msgs/msg/Header"](stamp=self._time(ns), frame_id=frame)

    def _sources(self, srcs):
        S = self.t["somv2v_msgs/msg/Source"]
        return [S(vehicle=s.vehicle, stamp_ns=int(s.stamp_ns), seq=int(s.seq),   # in range: ros2_problem
                  pub_time_ns=int(s.pub_time_ns)) for s in srcs]

    def _quat(self, yaw):
        return self.t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))

    def _vec(self, v, kind="Vector3"):
        return self.t[f"geometry_msgs/msg/{kind}"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def cloud(self, scan):
        fields, step, data = pack_xyz(scan.points)
        PF = self.t["sensor_msgs/msg/PointField"]
        return self.t["sensor_msgs/msg/PointCloud2"](
            header=self._header(scan.header.stamp_ns, scan.vehicle), height=1, width=len(scan.points),
            fields=[PF(name=n, offset=o, datatype=d, count=c) for n, o, d, c in fields], is_bigendian=False,
            point_step=step, row_step=step * len(scan.points), data=np.frombuffer(data, np.uint8), is_dense=True)

    def tf(self, scan):
        g = self.t
        x, y, z, yaw = (float(v) for v in scan.pose)
        tr = g["geometry_msgs/msg/Transform"](translation=self._vec((x, y, z)), rotation=self._quat(yaw))
        return g["tf2_msgs/msg/TFMessage"](transforms=[g["geometry_msgs/msg/TransformStamped"](
            header=self._header(scan.header.stamp_ns, "world"), child_frame_id=scan.vehicle, transform=tr)])

    def map_tf(self, m):
        """world -> the map's street-aligned frame (msgs/frames.py), so that RViz and Foxglove place a map scar
        computed on a turned grid; None for a map in the world frame (or a frame id this reader does not know)."""
        from msgs.frames import WORLD, frame_yaw_deg
        yaw = frame_yaw_deg(m.header.frame_id)
        if yaw is None or m.header.frame_id == WORLD:   # (world_yaw/0.000 too: the header keeps that name)
            return None
        g = self.t
        tr = g["geometry_msgs/msg/Transform"](translation=self._vec((0.0, 0.0, 0.0)),
                                              rotation=self._quat(np.radians(yaw)))
        return g["tf2_msgs/msg/TFMessage"](transforms=[g["geometry_msgs/msg/TransformStamped"](
            header=self._header(m.header.stamp_ns, "world"), child_frame_id=m.header.frame_id, transform=tr)])

    def odom(self, scan):
        g = self.t
        x, y, z, yaw = (float(v) for v in scan.pose)
        c, s = np.cos(yaw), np.sin(yaw)
        v = np.asarray(scan.velocity, float)
        v_body = (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])   # ROS: the twist is in child_frame_id
        pose = g["geometry_msgs/msg/Pose"](position=self._vec((x, y, z), "Point"), orientation=self._quat(yaw))
        twist = g["geometry_msgs/msg/Twist"](linear=self._vec(v_body), angular=self._vec((0, 0, 0)))
        return g["nav_msgs/msg/Odometry"](
            header=self._header(scan.header.stamp_ns, "world"), child_frame_id=scan.vehicle,
            pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=g["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))

    def channel_state(self, m):
        s = m.summary
        g = np.asarray(m.gain, np.complex64)
        return self.t["somv2v_msgs/msg/ChannelState"](
            header=self._header(m.header.stamp_ns, m.header.frame_id), link=m.link, tx=m.tx, rx=m.rx,
            delay_s=np.asarray(m.delay_s, np.float64), gain_re=g.real.astype(np.float32),
            gain_im=g.imag.astype(np.float32), doppler_hz=np.asarray(m.doppler_hz, np.float64),
            kind=np.asarray(m.kind, np.uint8), distance_m=float(s.get("distance_m", np.nan)),
            k_factor_db=float(s.get("k_factor_db", np.nan)), rms_delay_spread_s=float(s.get("rms_delay_spread_s", np.nan)),
            doppler_spread_hz=float(s.get("doppler_spread_hz", np.nan)), path_gain_db=float(s.get("path_gain_db", np.nan)),
            sources=self._sources(m.sources))

    def scatterer_map(self, m):
        d = np.asarray(m.density, np.float32)
        f = np.asarray(m.features, np.float32)
        return self.t["somv2v_msgs/msg/ScattererMap"](
            header=self._header(m.header.stamp_ns, m.header.frame_id), link=m.link, tx=m.tx, rx=m.rx,
            grid=int(d.shape[0]) if d.ndim == 2 else 0, density=d.ravel(), box=np.asarray(m.box, np.float64),
            feature_grid=int(f.shape[-1]) if f.ndim == 3 else 0, features=f.ravel(), n_valid=int(m.n_valid),
            tx_pose=np.asarray(m.tx_pose, np.float64), rx_pose=np.asarray(m.rx_pose, np.float64),
            tx_velocity=np.asarray(m.tx_velocity, np.float64), rx_velocity=np.asarray(m.rx_velocity, np.float64),
            scatterers=np.asarray(m.scatterers, np.float32).ravel(), scatterer_class=np.asarray(m.scatterer_class, np.uint8),
            scatterer_cluster=np.asarray(m.scatterer_cluster, np.int32), sources=self._sources(m.sources))


def write_ros2(path, messages, storage: str = "mcap") -> dict:
    """messages: iterable of (topic, somv2v message, time_ns). Writes a new rosbag2 directory at path."""
    ts = typestore()
    from rosbags.rosbag2 import StoragePlugin, Writer
    if storage not in ("mcap", "sqlite3"):
        raise LogFormatError(f"ROS 2 storage {storage!r}: use mcap or sqlite3")
    conv = Ros2Converter(ts)
    counts = {}
    w = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    conns = {}

    def put(topic, msgtype, msg, t):
        if topic not in conns:
            conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
        w.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))
        counts[topic] = counts.get(topic, 0) + 1
    with w:
        for topic, m, t in messages:
            kind = type(m).__name__
            if kind == "LidarScan":
                put(f"/{m.vehicle}/points", "sensor_msgs/msg/PointCloud2", conv.cloud(m), t)
                put(f"/{m.vehicle}/odom", "nav_msgs/msg/Odometry", conv.odom(m), t)
                put("/tf", "tf2_msgs/msg/TFMessage", conv.tf(m), t)
            elif kind == "ScattererMap":
                tf = conv.map_tf(m)
                if tf is not None:
                    put("/tf", "tf2_msgs/msg/TFMessage", tf, t)
                put(topic, "somv2v_msgs/msg/ScattererMap", conv.scatterer_map(m), t)
            elif kind == "ChannelState":
                put(topic, "somv2v_msgs/msg/ChannelState", conv.channel_state(m), t)
    return counts
