"""`somv2v bag import`: fixtures written by the formats' own libraries from simulated scans, imported back.

Every format must give back the native scans (points, pose, velocity; stamps on the frame
clock), and the imported scans must give the same ChannelStates as the native ones.
"""
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("pypcd4")
pytest.importorskip("plyfile")

import msgs  # noqa: E402
from somv2v.io.errors import LogFormatError  # noqa: E402
from somv2v.io.frames import ned_pose_to_enu  # noqa: E402
from somv2v.world.lidar import sensor_to_world  # noqa: E402

from runtime.bag import read_bag  # noqa: E402
from runtime.bag_import import ImportOptions, import_log  # noqa: E402

from . import io_fixtures as fx  # noqa: E402

FRAMES = 5
ROS_MAP = "/Car1/points=Car1,/Car2/points=Car2"
ODOM_MAP = "/Car1/odom=Car1,/Car2/odom=Car2"


@pytest.fixture(scope="module")
def native():
    return fx.simulated(("Car1", "Car2"), FRAMES)


def imported(path):
    return [msgs.decode(m.payload) for m in read_bag(path)]


def assert_same_scans(got, native, t0_ns=0, shift=(0.0, 0.0, 0.0), atol_pose=1e-9, atol_vel=1e-9):
    assert len(got) == sum(len(v) for v in native.values())
    for m in got:
        s = native[m.vehicle][m.snapshot - 1]
        assert m.header.stamp_ns - t0_ns == s.stamp_ns
        assert m.points.dtype == np.float32 and np.array_equal(m.points, s.points)
        np.testing.assert_allclose(m.pose[:3], s.pose[:3] - np.asarray(shift), atol=atol_pose)
        assert abs(np.angle(np.exp(1j * (m.pose[3] - s.pose[3])))) < 1e-9
        np.testing.assert_allclose(m.velocity, s.velocity, atol=atol_vel)


# ---- the pieces -----------------------------------------------------------------------------------------

def test_pointcloud2_layouts_decode_from_offsets():
    from somv2v.io.pointcloud2 import xyz
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    scan = fx.simulated(("Car1", "Car2"), FRAMES)["Car1"][0]
    for layout in (fx.VELODYNE_LAYOUT, fx.ODD_LAYOUT):
        msg = fx.cloud_msg(ts, scan, "lidar", layout)
        assert np.array_equal(xyz(msg), scan.points)
    # two rows with row padding, and NaN points (a non-dense cloud) dropped
    pts = np.arange(24, dtype=np.float32).reshape(8, 3)
    pts[5] = np.nan
    rows = [pts[:4], pts[4:]]
    data = b"".join(r.astype("<f4").tobytes() + b"\0" * 8 for r in rows)   # 48 bytes of points + 8 of padding
    fields = [{"name": c, "offset": 4 * i, "datatype": 7, "count": 1} for i, c in enumerate("xyz")]
    msg = {"fields": fields, "is_bigendian": False, "point_step": 12, "row_step": 56, "width": 4, "height": 2,
           "data": data}
    got = xyz(msg)
    assert np.array_equal(got, pts[np.isfinite(pts).all(1)])


@pytest.mark.parametrize("ros1", [False, True])
def test_header_read_without_deserializing_matches_rosbags(ros1):
    """The importer's first pass reads only a cloud's stamp and frame from its bytes."""
    from rosbags.typesys import Stores, get_typestore

    from somv2v.io.rosbag import _cloud_header
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    scan = fx.simulated(("Car1", "Car2"), FRAMES)["Car2"][3]
    msg = fx.cloud_msg(ts, scan, "car2/velodyne", fx.VELODYNE_LAYOUT, ros1)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_123, 456_789_012
    raw = (ts.serialize_ros1 if ros1 else ts.serialize_cdr)(msg, "sensor_msgs/msg/PointCloud2")
    assert _cloud_header(raw, ros1) == (1_700_000_123_456_789_012, "car2/velodyne")


@pytest.mark.parametrize("ros1", [False, True])
@pytest.mark.parametrize("layout", ["velodyne", "odd"])
def test_pointcloud2_parsed_in_place_equals_rosbags(ros1, layout):
    """The importer's second pass parses PointCloud2 bytes itself (no copy): same fields and points as rosbags."""
    from rosbags.typesys import Stores, get_typestore

    from somv2v.io.pointcloud2 import xyz
    from somv2v.io.rosbag import parse_pointcloud2
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    scan = fx.simulated(("Car1", "Car2"), FRAMES)["Car1"][2]
    msg = fx.cloud_msg(ts, scan, "a/b", fx.VELODYNE_LAYOUT if layout == "velodyne" else fx.ODD_LAYOUT, ros1)
    raw = (ts.serialize_ros1 if ros1 else ts.serialize_cdr)(msg, "sensor_msgs/msg/PointCloud2")
    got = parse_pointcloud2(raw, ros1)
    assert got["frame_id"] == "a/b" and got["width"] == msg.width and got["point_step"] == msg.point_step
    assert [(f["name"], f["offset"], f["datatype"]) for f in got["fields"]] == \
        [(f.name, f.offset, f.datatype) for f in msg.fields]
    assert got["is_bigendian"] == msg.is_bigendian
    assert np.array_equal(xyz(got), scan.points)
    assert parse_pointcloud2(raw[:len(raw) // 2], ros1) is None     # truncated: rosbags takes over


def test_pointcloud2_without_z_names_the_layout():
    from somv2v.io.pointcloud2 import xyz
    msg = {"fields": [{"name": "x", "offset": 0, "datatype": 7, "count": 1},
                      {"name": "y", "offset": 4, "datatype": 7, "count": 1},
                      {"name": "range", "offset": 8, "datatype": 7, "count": 1}],
           "is_bigendian": False, "point_step": 12, "row_step": 12, "width": 1, "height": 1, "data": bytes(12)}
    with pytest.raises(LogFormatError, match=r"/car1/points: no field z .*fields: x, y, range"):
        xyz(msg, "/car1/points")


def test_ned_to_rep103_conversion():
    # AirSim NED: a sensor 2 m up (z = -2), 10 m north, facing east (yaw +90 deg about NED's down axis)
    T_ned = np.eye(4)
    T_ned[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T_ned[:3, 3] = [10.0, 0.0, -2.0]
    T = ned_pose_to_enu(T_ned)
    np.testing.assert_allclose(T[:3, 3], [0.0, 10.0, 2.0])        # ENU: 0 east, 10 north, 2 up
    # facing east in ENU is yaw 0 (x axis = east)
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0], atol=1e-12)
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    # a point 5 m ahead, 1 m right, 0.5 m below the sensor (FRD) lands at the same place either way
    p_frd = np.array([5.0, 1.0, 0.5])
    world_ned = T_ned[:3, :3] @ p_frd + T_ned[:3, 3]
    from somv2v.io.frames import NED_TO_ENU, frd_points_to_flu
    p_flu = frd_points_to_flu(p_frd[None])[0]
    np.testing.assert_allclose(T[:3, :3] @ p_flu + T[:3, 3], NED_TO_ENU @ world_ned, atol=1e-6)
    np.testing.assert_allclose(T[:3, :3] @ p_flu + T[:3, 3], [5.0, 9.0, 1.5], atol=1e-6)


def test_tilted_sensor_points_are_levelled():
    from somv2v.io.frames import level, pose_matrix
    T = pose_matrix((1.0, 2.0, 1.8), rpy=(0.05, -0.1, 0.7))
    pts = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32) * 10
    lp, pose4 = level(pts, T)
    np.testing.assert_allclose(sensor_to_world(lp, pose4), pts @ T[:3, :3].T + T[:3, 3], atol=1e-4)
    assert np.isclose(pose4[3], 0.7)


def test_align_resamples_20hz_and_bounds_the_skew():
    from somv2v.io.timeline import SensorFrame, align
    pts = np.zeros((1, 3), np.float32)
    a = [SensorFrame(k * 50_000_000, pts, np.eye(4)) for k in range(20)]                # 20 Hz
    b = [SensorFrame(k * 100_000_000 + 8_000_000, pts, np.eye(4)) for k in range(10)]   # 10 Hz, 8 ms late
    r = align({"A": a, "B": b}, 10.0, 0.010)
    # the clock sits between the two sensors' phases (4 ms from each), where the summed skew is least
    assert r.stamps_ns[:3] == [4_000_000, 104_000_000, 204_000_000]
    assert [f.stamp_ns for f in r.frames["B"]] == [k * 100_000_000 + 8_000_000 for k in range(len(r.stamps_ns))]
    # A's nearest sweep to each tick: the 20 Hz sweep at 0, 100, 200 ms ... (8 ms away), never the 50 ms ones
    assert all(f.stamp_ns % 100_000_000 == 0 for f in r.frames["A"])
    with pytest.raises(LogFormatError, match="A: 3 of 3 sweeps share a stamp"):
        align({"A": [SensorFrame(0, pts, np.eye(4)) for _ in range(3)], "B": b}, 10.0, 0.010)
    with pytest.raises(LogFormatError, match="no common frame within 5 ms"):
        align({"A": [SensorFrame(0, pts, np.eye(4))], "B": [SensorFrame(12_000_000, pts, np.eye(4))]}, 10.0, 0.005)


# ---- round trips per format -----------------------------------------------------------------------------

@pytest.mark.parametrize("version,storage,poses,layout", [
    (2, "sqlite3", "odom", "velodyne"), (2, "mcap", "tf", "velodyne"), (1, "bag", "odom", "odd"), (1, "bag", "tf", "odd")])
def test_rosbag_round_trip(tmp_path, native, version, storage, poses, layout):
    path = tmp_path / ("in.bag" if version == 1 else f"in_{storage}")
    fx.write_rosbag(path, native, version, storage, poses, fx.VELODYNE_LAYOUT if layout == "velodyne" else fx.ODD_LAYOUT)
    opt = ImportOptions(topic_map=ROS_MAP)
    if poses == "odom":
        opt.odom_map, opt.mount = ODOM_MAP, "0.3,0,1.2"
    out = tmp_path / "out.mcap"
    r = import_log([str(path)], out, opt)
    assert r["frames"] == FRAMES and r["vehicles"] == ["Car1", "Car2"]
    assert_same_scans(imported(out), native)


def test_kitti_raw_round_trip_with_first_pose_origin(tmp_path, native):
    d = fx.write_kitti_raw(tmp_path, native["Car1"])
    out = tmp_path / "out.mcap"
    s0 = native["Car1"][0].pose
    import_log([f"{d}=Car1"], out, ImportOptions(origin="first", sensor_height_m=float(s0[2])))
    got = imported(out)
    assert_same_scans(got, {"Car1": native["Car1"]}, t0_ns=got[0].header.stamp_ns, shift=(s0[0], s0[1], 0.0),
                      atol_pose=1e-6, atol_vel=1e-9)
    assert np.allclose(got[0].pose[:3], [0, 0, s0[2]])


def test_kitti_odometry_round_trip(tmp_path, native):
    seq, W0 = fx.write_kitti_odometry(tmp_path, native["Car1"])
    out = tmp_path / "out.mcap"
    import_log([f"{seq}=Car1"], out)
    for m in imported(out):
        s = native["Car1"][m.snapshot - 1]
        want = sensor_to_world(s.points, s.pose) @ np.linalg.inv(W0)[:3, :3].T + np.linalg.inv(W0)[:3, 3]
        np.testing.assert_allclose(sensor_to_world(m.points, m.pose), want, atol=1e-5)
        assert m.header.stamp_ns == s.stamp_ns
    # the world is the first LiDAR frame: the first pose is the origin
    assert np.allclose(imported(out)[0].pose, 0, atol=1e-9)


def test_pcd_folder_round_trip(tmp_path, native):
    d1, d2 = fx.write_pcd_folder(tmp_path / "c1", native["Car1"]), fx.write_pcd_folder(tmp_path / "c2", native["Car2"])
    out = tmp_path / "out.mcap"
    import_log([f"{d1}=Car1", f"{d2}=Car2"], out)
    assert_same_scans(imported(out), native)


def test_synthsom_ned_20hz_folder_round_trip(tmp_path, native):
    d1 = fx.write_ned_folder(tmp_path / "c1", native["Car1"])
    d2 = fx.write_ned_folder(tmp_path / "c2", native["Car2"])
    assert len(list(d1.glob("*.ply"))) == 2 * FRAMES - 1
    out = tmp_path / "out.mcap"
    r = import_log([f"{d1}=Car1", f"{d2}=Car2"], out, ImportOptions(frame="ned"))
    assert r["frames"] == FRAMES      # the 20 Hz in-between sweeps are left out on the 10 Hz clock
    assert_same_scans(imported(out), native, atol_pose=1e-12, atol_vel=1e-12)


def test_velodyne_pcap(tmp_path):
    pytest.importorskip("velodyne_decoder")
    p = fx.write_vlp16_pcap(tmp_path / "vlp16.pcap", revolutions=4.5)
    out = tmp_path / "out.mcap"
    r = import_log([f"{p}=Car1"], out, ImportOptions(fixed_pose="1,2,1.8,0.3", max_skew_ms=10))
    got = imported(out)
    assert r["frames"] == len(got) >= 3
    for m in got:
        rng = np.linalg.norm(m.points, axis=1)
        assert np.all(np.abs(rng - 10.0) < 0.01)                       # the round wall at 10 m
        el = np.degrees(np.arcsin(m.points[:, 2] / rng))
        assert set(np.round(el).astype(int)) == set(fx.VLP16_ELEVATIONS_DEG)
        assert len(m.points) > 16 * 1700                              # a whole revolution at 0.2 deg
        np.testing.assert_allclose(m.pose, [1, 2, 1.8, 0.3])
    st = [m.header.stamp_ns for m in got]
    assert np.all(np.diff(st) == 100_000_000)


# ---- the same channel ------------------------------------------------------------------------------------

def channel_states(scans_by_stamp, links):
    """The pipeline in-process (scar FramePipeline + channel ChannelBank, the nodes' own classes)."""
    from nodes.channel import ChannelBank
    from nodes.scar import FramePipeline
    from nodes.scar_model import load_model
    from somv2v.channel.api import ChannelParams
    pipe = FramePipeline([(l, *l.split("-")) for l in links], load_model(None, 1), threads=1)
    bank = ChannelBank(ChannelParams.load("high"))
    out = {}
    for stamp in sorted(scans_by_stamp):
        for m in pipe.run(scans_by_stamp[stamp], stamp):
            state, _ = bank.update(m)
            out[(m.link, stamp)] = state
    return out


def by_stamp(scans, t0=0):
    out = {}
    for m in scans:
        out.setdefault(m.header.stamp_ns - t0, {})[m.vehicle] = m
    return out


def native_msgs(native):
    from nodes.lidar_sim import to_msg
    return [to_msg(s, k) for v in native for k, s in enumerate(native[v])]


def assert_same_states(a, b):
    assert set(a) == set(b) and a
    for k in a:
        x, y = a[k], b[k]
        assert len(x.delay_s) == len(y.delay_s) and np.array_equal(x.kind, y.kind), k
        np.testing.assert_allclose(x.delay_s, y.delay_s, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(x.gain, y.gain, rtol=1e-4, atol=1e-9)
        np.testing.assert_allclose(x.doppler_hz, y.doppler_hz, rtol=1e-6, atol=1e-6)
        for key in msgs.SUMMARY_KEYS:
            assert np.isclose(x.summary[key], y.summary[key], rtol=1e-5, equal_nan=True), (k, key)


@pytest.mark.parametrize("fmt", ["ros2-sqlite3", "ned-folder"])
def test_imported_scans_give_the_native_channel_states(tmp_path, native, fmt):
    out = tmp_path / "out.mcap"
    if fmt == "ros2-sqlite3":
        fx.write_rosbag(tmp_path / "in", native, 2, "sqlite3", "odom")
        import_log([str(tmp_path / "in")], out, ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP, mount="0.3,0,1.2"))
    else:
        fx.write_ned_folder(tmp_path / "c1", native["Car1"])
        fx.write_ned_folder(tmp_path / "c2", native["Car2"])
        import_log([f"{tmp_path / 'c1'}=Car1", f"{tmp_path / 'c2'}=Car2"], out, ImportOptions(frame="ned"))
    links = ["Car1-Car2", "Car2-Car1"]
    assert_same_states(channel_states(by_stamp(imported(out)), links), channel_states(by_stamp(native_msgs(native)), links))


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_ros2_mcap_bag_through_the_full_graph_gives_the_native_channel_states(tmp_path, native):
    """Import a ROS 2 (mcap) bag, replay it into scar + channel processes: the ChannelStates equal the native
    scans' (computed in-process by the same classes)."""
    from runtime.graph import GraphRun
    fx.write_rosbag(tmp_path / "in", native, 2, "mcap", "tf")
    out = tmp_path / "out.mcap"
    rc = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "import", str(tmp_path / "in"), "-o", str(out),
                         "--map", ROS_MAP], capture_output=True, text=True, timeout=120)
    assert rc.returncode == 0, rc.stderr
    links = ["Car1-Car2", "Car2-Car1"]
    with GraphRun(links, channel_procs=1) as g:
        g.wait_ready()
        rp = g.replay(out, rate=0.5)
        states, last, end = [], time.monotonic(), time.monotonic() + 120
        while time.monotonic() < end:   # as GraphRun.collect, keeping the messages
            r = g.sub.recv(0.1)
            if r is not None:
                states.append(r[1])
                last = time.monotonic()
            elif rp.poll() is not None and time.monotonic() - last > 2.0:
                break
        rp.wait(10)
        log = g.log_text()
    got = {(m.link, m.header.stamp_ns): m for m in states}
    assert len(states) == len(got) == FRAMES * len(links), log[-2000:]
    assert_same_states(got, channel_states(by_stamp(native_msgs(native)), links))


# ---- bad input: one line, exit 2, nothing half-written ----------------------------------------------------

def cli(*args):
    return subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "import", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_bad_inputs_stop_with_one_line(tmp_path, native):
    fx.write_rosbag(tmp_path / "in", native, 2, "sqlite3", "odom")
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\nnot really")
    fx.write_rosbag(tmp_path / "noz", native, 2, "sqlite3", "odom", fx.NO_Z_LAYOUT)
    fx.write_rosbag(tmp_path / "badq", native, 2, "sqlite3", "odom", zero_quat_at=2)
    folder = fx.write_pcd_folder(tmp_path / "pcd", native["Car1"])
    lines = (folder / "poses.csv").read_text().splitlines()
    (folder / "poses.csv").write_text("\n".join(lines[:-1]) + "\n")     # the last sweep has no pose
    out = tmp_path / "out.mcap"
    out.write_bytes(b"an older bag")
    cases = [
        ([tmp_path / "in", "-o", out, "--map", "/Car9/points=Car9", "--odom", ODOM_MAP], "topic /Car9/points is not in the bag"),
        ([tmp_path / "in", "-o", out, "--map", "/Car1/odom=Car1"], "/Car1/odom is nav_msgs/msg/Odometry, not sensor_msgs/PointCloud2"),
        ([tmp_path / "in", "-o", out, "--map", ROS_MAP], "no pose for Car1: no /tf in the bag and no --odom"),
        ([tmp_path / "junk.bag", "-o", out, "--map", ROS_MAP], "not a readable ROS bag"),
        ([tmp_path / "badq", "-o", out, "--map", ROS_MAP, "--odom", ODOM_MAP], "/Car1/odom: quaternion [0.0, 0.0, 0.0, 0.0] is not a rotation"),
        ([tmp_path / "noz", "-o", out, "--map", ROS_MAP, "--odom", ODOM_MAP], "/Car1/points: no field z in the PointCloud2"),
        ([f"{folder}=Car1", "-o", out], "no pose for 00004.pcd"),
        ([tmp_path / "nothing", "-o", out], "no such file or folder"),
        ([f"{folder}=Car1", "-o", out, "--origin", "here"], "origin 'here'"),
    ]
    for args, want in cases:
        r = cli(*args, "--force")      # an import that fails leaves the bag it would replace as it was
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and want in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr
    assert out.read_bytes() == b"an older bag"                 # untouched
    assert sorted(p.name for p in tmp_path.iterdir() if "partial" in p.name) == []


def test_interrupted_import_leaves_no_bag(tmp_path, native, monkeypatch):
    from somv2v.io import scans as scans_mod
    fx.write_rosbag(tmp_path / "in", native, 2, "sqlite3", "odom")
    real = scans_mod.records

    def failing(*a, **k):
        for i, r in enumerate(real(*a, **k)):
            if i == 3:
                raise LogFormatError("simulated failure halfway")
            yield r
    monkeypatch.setattr(scans_mod, "records", failing)
    out = tmp_path / "out.mcap"
    with pytest.raises(LogFormatError):
        import_log([str(tmp_path / "in")], out, ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP))
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.suffix == ".partial"]


def test_txt_folder_with_yaw_pose_table_round_trip(tmp_path, native):
    """x y z columns (space-separated, extra columns ignored), a pose table with t and yaw, no velocities."""
    d = tmp_path / "txt"
    d.mkdir()
    rows = ["t x y z yaw"]
    for i, s in enumerate(native["Car1"]):
        np.savetxt(d / f"{i:04d}.txt", np.c_[s.points, np.ones(len(s.points))], fmt="%.9g")
        rows.append(" ".join(repr(float(v)) for v in (s.stamp_ns / 1e9, *s.pose)))
    (d / "poses.txt").write_text("\n".join(rows) + "\n")
    out = tmp_path / "out.mcap"
    import_log([f"{d}=Car1"], out)
    got = imported(out)
    assert len(got) == FRAMES
    for m in got:
        s = native["Car1"][m.snapshot - 1]
        assert m.header.stamp_ns == s.stamp_ns and np.array_equal(m.points, s.points)   # %.9g keeps float32
        np.testing.assert_allclose(m.pose, s.pose, atol=1e-12)
        np.testing.assert_allclose(m.velocity, s.velocity, atol=1e-6)   # differentiated: the cars move evenly


def test_hostile_logs_stop_with_one_line_instead_of_hanging_or_parking_the_car(tmp_path, native):
    """Review (a second hostile-input probe, eighteenth session): each case hung the import, wrote a wrong
    bag with rc 0, replaced a device node or raised a traceback."""
    import os
    import re
    folder = fx.write_pcd_folder(tmp_path / "pcd", native["Car1"])
    poses = (folder / "poses.csv").read_text().splitlines()
    zero = tmp_path / "zero"   # one sweep's stamp unset (0) among epoch stamps: the 10 Hz clock stepped 1.7e9 s
    zero.mkdir()
    for f in folder.iterdir():
        (zero / f.name).write_bytes(f.read_bytes())
    head, first, rest = poses[0], poses[1], poses[2:]
    cols = head.split(",")
    ti = cols.index("t") if "t" in cols else cols.index("stamp_ns")
    shift = lambda row, k: ",".join(str(float(c) + k) if j == ti else c for j, c in enumerate(row.split(",")))  # noqa: E731
    (zero / "poses.csv").write_text("\n".join([head, ",".join("0" if j == ti else c for j, c in enumerate(first.split(",")))]
                                              + [shift(r, 1.7e9 if cols[ti] == "t" else 1.7e18) for r in rest]) + "\n")
    nan = tmp_path / "nan"
    nan.mkdir()
    for f in folder.iterdir():
        (nan / f.name).write_bytes(f.read_bytes())
    (nan / "poses.csv").write_text("\n".join([head] + [",".join("nan" if j == ti and i == 1 else c
                                                               for j, c in enumerate(r.split(",")))
                                                      for i, r in enumerate(poses[1:])]) + "\n")
    raw = fx.write_kitti_raw(tmp_path / "raw", native["Car1"])
    ts = raw / "oxts" / "timestamps.txt"
    ts.write_text("\n".join(ts.read_text().splitlines()[:2]) + "\n")   # fewer stamps than OXTS files
    odo, _ = fx.write_kitti_odometry(tmp_path / "odo", native["Car1"])
    calib = odo / "calib.txt"
    calib.write_text(re.sub(r"(?m)^Tr:.*$", "Tr: " + " ".join(["0"] * 12), calib.read_text()))
    out = tmp_path / "out.mcap"
    cases = [
        ([f"{zero}=Car1", "-o", out], "an unset or wrong stamp"),
        ([f"{nan}=Car1", "-o", out], "is not a time"),
        ([f"{folder}=Car1", "-o", out, "--rate", "inf"], "rate inf Hz"),
        ([f"{folder}=Car1", "-o", out, "--rate", "1e12"], "rate"),
        ([f"{folder}=Car1", "-o", out, "--max-skew-ms", "inf"], "max skew"),
        ([f"{raw}=Car1", "-o", out], "2 stamps for"),
        ([f"{odo}=Car1", "-o", out], "singular"),
    ]
    if hasattr(os, "mkfifo"):
        fifo = tmp_path / "fifo.mcap"
        os.mkfifo(fifo)
        cases.append(([f"{folder}=Car1", "-o", fifo], "not a regular file"))
    for args, want in cases:
        r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "import", *map(str, args)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and want in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    if hasattr(os, "mkfifo"):
        import stat
        assert stat.S_ISFIFO(os.stat(tmp_path / "fifo.mcap").st_mode)    # not replaced by a file
    good = tmp_path / "good.mcap"
    import_log([f"{folder}=Car1"], good)
    mask = os.umask(0)
    os.umask(mask)
    assert (os.stat(good).st_mode & 0o777) == (0o666 & ~mask)   # a new file's mode, not mkstemp's 0600


@pytest.mark.parametrize("stamp", ["99999999999999999999", "-99999999999999999999", "9223372036854775808"])
def test_a_stamp_ns_past_int64_is_refused_in_one_line(tmp_path, stamp):
    """Review finding (30th session): a poses.csv stamp_ns too large for int64 ended `bag import` with an
    OverflowError traceback (read_pose_table's exact integer path), where -100 got the one-line refusal."""
    d = tmp_path / "pcd"
    d.mkdir()
    for i in (0, 1):
        (d / f"{i}.bin").write_bytes(np.array([[1, 2, 3, 0], [4, 5, 6, 0]], np.float32).tobytes())
    (d / "poses.csv").write_text(f"x,y,z,yaw,stamp_ns\n0,0,0,0,0\n1,0,0,0,{stamp}\n")
    out = tmp_path / "out.mcap"
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "import", f"{d}=Car1", "-o", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "row 2: stamp_ns" in r.stderr and "is not a time" in r.stderr
    assert not out.exists()


def test_a_pose_beyond_the_graphs_range_is_refused_in_one_short_line(tmp_path):
    """Review finding (30th session): a pose of 1e300 m was refused in one line, but the line held the distance
    as 300 digits of km."""
    d = tmp_path / "pcd"
    d.mkdir()
    for i in (0, 1):
        (d / f"{i}.bin").write_bytes(np.array([[1, 2, 3, 0], [4, 5, 6, 0]], np.float32).tobytes())
    (d / "poses.csv").write_text("x,y,z,yaw,t\n1e300,0,0,0,0\n1e300,0,0,0,0.1\n")
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "import", f"{d}=Car1", "-o",
                        str(tmp_path / "o.mcap")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "1e+297 km from the world origin" in r.stderr and len(r.stderr) < 400, r.stderr


@pytest.mark.parametrize("restart", [True, False])
def test_a_log_whose_stamps_begin_again_is_said_to_overlap_and_what_was_left_out_is_counted(tmp_path, restart):
    """Fault review (30th session): a bag holding a sensor restart (Car1's stamps 0-5.9 s, then 0-1.9 s again)
    exported to ROS 2 and imported back lost 20 of its 80 sweeps, and the import said "0 ticks left out". The
    two runs interleave on the frame clock, one sweep a tick: the import now counts the sweeps on no tick and
    warns, in one line a vehicle, that its stamps overlap."""
    d = tmp_path / "pcd"
    d.mkdir()
    t = [i / 10 for i in range(60)] + ([i / 10 for i in range(20)] if restart else [6 + i / 10 for i in range(20)])
    for i in range(len(t)):
        (d / f"{i}.bin").write_bytes(np.array([[5, 2, 1, 0], [4, 5, 1, 0]], np.float32).tobytes())
    (d / "poses.csv").write_text("x,y,z,yaw,t\n" + "".join(f"{0.1 * i},0,0,0,{ti}\n" for i, ti in enumerate(t)))
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "import", f"{d}=Car1", "-o",
                        str(tmp_path / "o.mcap")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if "its stamps overlap" in ln]
    if restart:
        assert "(60 frames x Car1;" in r.stdout and "20 input sweeps on no frame tick" in r.stdout, r.stdout
        assert len(warn) == 1 and "Car1: 20 frame ticks" in warn[0] and "20 of its sweeps left out" in warn[0]
    else:
        assert "(80 frames x Car1;" in r.stdout and "0 input sweeps on no frame tick" in r.stdout, r.stdout
        assert not warn


def test_overlapping_pointcloud2_fields_are_refused():
    # review, eighteenth session: float64 x, y, z 4 bytes apart decoded to garbage coordinates without a word
    from somv2v.io.pointcloud2 import FLOAT64, xyz
    msg = {"fields": [{"name": c, "offset": 4 * i, "datatype": FLOAT64, "count": 1} for i, c in enumerate("xyz")],
           "is_bigendian": False, "point_step": 24, "row_step": 24, "width": 1, "height": 1, "data": bytes(24)}
    with pytest.raises(LogFormatError, match="fields x and y overlap"):
        xyz(msg, "/car1/points")
    for i, f in enumerate(msg["fields"]):
        f["offset"] = 8 * i     # side by side: read
    assert xyz(msg).shape == (1, 3)


def test_scans_without_a_finite_point_are_kept_and_warned_about(tmp_path, native):
    import copy
    scans = [copy.copy(s) for s in native["Car1"]]
    for s in scans[1:3]:
        s.points = np.full((50, 3), np.nan, np.float32)   # a covered sensor: a cloud of NaNs
    folder = fx.write_pcd_folder(tmp_path / "pcd", scans)
    out = tmp_path / "out.mcap"
    r = cli(f"{folder}=Car1", "-o", out)
    assert r.returncode == 0, r.stderr
    assert f"warning: 2 of the {len(scans)} scans have no finite point" in r.stderr
    got = imported(out)
    assert len(got) == len(scans) and sum(len(s.points) == 0 for s in got) == 2


# ---- a logs probe (22nd session): real robots' bag layouts ---------------------------------------------

def test_odometry_poses_take_the_lidar_mount_from_tf_static_when_no_mount_is_given(tmp_path, native, caplog):
    """Odometry of base_link, clouds in the lidar frame, the mount on /tf_static: the body's pose was taken as
    the sensor's, every point off by the mount (1.7 m in the probe), a yawed mount mirrored."""
    import logging
    path = fx.write_rosbag(tmp_path / "robot", native, 2, "sqlite3", "odom", odom_mount_on_tf=True)
    out = tmp_path / "out.mcap"
    import_log([str(path)], out, ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP))
    assert_same_scans(imported(out), native)
    # without the mount anywhere: the sensor at the body's pose, said once
    path2 = fx.write_rosbag(tmp_path / "bare", native, 2, "sqlite3", "odom")
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        import_log([str(path2)], tmp_path / "o2.mcap", ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP))
    assert "give --mount" in caplog.text and "Car1/base_link" in caplog.text


def test_a_tf_edge_published_once_is_held_for_the_whole_log(tmp_path, native, caplog):
    """A world->map edge sent once on /tf (not /tf_static) cut the import to the half second around it, with a
    warning that blamed 'its last pose'."""
    import logging
    path = fx.write_rosbag(tmp_path / "once", native, 2, "mcap", "tf", root_once_on_tf=True)
    out = tmp_path / "out.mcap"
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        r = import_log([str(path)], out, ImportOptions(topic_map=ROS_MAP))
    assert r["frames"] == FRAMES and "one transform in the whole bag" in caplog.text
    assert_same_scans(imported(out), native)


def test_two_lidar_topics_for_one_vehicle_are_refused(tmp_path, native):
    """Two topics mapped to one vehicle were interleaved as one sensor's sweeps, posed with whichever frame came
    first: half the sweeps dropped without a word, the rest up to 37 m off in the probe."""
    path = fx.write_rosbag(tmp_path / "in", native, 2, "sqlite3", "tf")
    with pytest.raises(LogFormatError, match="Car1 is given 2 LiDAR topics"):
        import_log([str(path)], tmp_path / "o.mcap", ImportOptions(topic_map="/Car1/points=Car1,/Car2/points=Car1"))


def test_an_odometry_mount_on_tf_that_begins_after_the_first_sweep_is_still_found(caplog):
    """Review (22nd session): the mount was looked up at the first sweep only; a base_link -> lidar edge sent on
    /tf (constant, at 10 Hz) from a second later was then dropped, with a warning that /tf did not link them."""
    import logging
    from types import SimpleNamespace as NS

    from somv2v.io.rosbag import TfTree, _odom_mount

    def ts(t_s, parent, child, xyz):
        h = NS(frame_id=parent, stamp=NS(sec=int(t_s), nanosec=int(round((t_s % 1) * 1e9))))
        tr = NS(translation=NS(x=xyz[0], y=xyz[1], z=xyz[2]), rotation=NS(x=0.0, y=0.0, z=0.0, w=1.0))
        return NS(child_frame_id=child, header=h, transform=tr)
    tf = TfTree()
    for k in range(20):
        tf.add(ts(11.0 + 0.1 * k, "base_link", "velodyne", (0.3, 0.0, 1.7)), static=False)
    tf.finish()
    sweeps = [int((10.0 + 0.1 * k) * 1e9) for k in range(40)]    # the first second has no mount sample
    M = _odom_mount("bag", "Car1", {"base_link"}, "velodyne", tf, sweeps)
    assert M is not None and np.allclose(M[:3, 3], [0.3, 0.0, 1.7])
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        assert _odom_mount("bag", "Car1", {""}, "velodyne", tf, sweeps) is None
        assert _odom_mount("bag", "Car1", {"base_footprint"}, "velodyne", tf, sweeps) is None
    assert "no child_frame_id" in caplog.text and "does not link them" in caplog.text
