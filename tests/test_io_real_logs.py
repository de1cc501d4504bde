"""`somv2v bag import` of what real logs hold and the simulator never writes (a logs review, 31st session).

Each finding was reproduced here first: a localisation dropout bridged by a straight line, a driver's
no-return points on the antenna, vehicles posed in unrelated frames, an Odometry twist of zeros, two
free-running LiDARs out of phase, a field-less empty cloud, a re-published /tf_static, a velocity taken
across a clock jump.
"""
import logging
from types import SimpleNamespace as NS

import numpy as np
import pytest

from somv2v.io.errors import LogFormatError
from somv2v.io.timeline import PoseTrack, SensorFrame, align, attach_poses, velocities_from_poses

from . import io_fixtures as fx

S = 1_000_000_000


def _turning_track(stamps_s):
    """A car on a circle of 20 m radius at 8 m/s: interpolating across a long gap cuts the arc."""
    th = 0.4 * np.asarray(stamps_s)
    poses = np.tile(np.eye(4), (len(th), 1, 1))
    poses[:, 0, 3], poses[:, 1, 3] = 20 * np.cos(th), 20 * np.sin(th)
    return PoseTrack((np.asarray(stamps_s) * S).round().astype(np.int64), poses, name="odometry of Car1")


def test_a_gap_in_the_poses_is_not_bridged_and_its_sweeps_are_dropped_and_counted(caplog):
    """No pose from 0.8 to 2.3 s (a 1.5 s dropout while turning): the sweeps in it were interpolated along the
    chord, 0.4-1.7 m off, with no word."""
    track = _turning_track([k / 10 for k in range(9)] + [2.3 + k / 10 for k in range(8)])
    frames = [SensorFrame(int(k * S // 10), np.zeros((1, 3), np.float32)) for k in range(31)]
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        attach_poses(frames, track)
    kept = [f.stamp_ns / S for f in frames]
    assert kept == pytest.approx([k / 10 for k in range(9)] + [2.3 + k / 10 for k in range(8)])
    assert "14 in 1 gap(s) of the poses, the longest 0.800 .. 2.300 s" in caplog.text
    for f in frames:   # every kept sweep is where the car was
        th = 0.4 * f.stamp_ns / S
        assert np.allclose(f.pose[:2, 3], [20 * np.cos(th), 20 * np.sin(th)], atol=1e-9)
    # poses 1 s apart (a 1 Hz GNSS) are still interpolated: no sweep is over 0.5 s from one
    slow = _turning_track([0.0, 1.0, 2.0])
    frames = [SensorFrame(int(k * S // 10), np.zeros((1, 3), np.float32)) for k in range(21)]
    attach_poses(frames, slow)
    assert len(frames) == 21
    # no sweep posed at all is still an error
    with pytest.raises(LogFormatError, match="no pose near"):
        attach_poses([SensorFrame(int(1.5 * S), None)], track)


def test_a_velocity_is_not_differentiated_across_a_clock_jump():
    """The two scans either side of a 1-hour jump got 0 m/s (8 m/s over 3600 s), where the car drove at 8."""
    t = [0.0, 0.1, 0.2, 3600.0, 3600.1, 3600.2]
    frames = [SensorFrame(int(round(x * S)), None, np.eye(4)) for x in t]
    for f, x in zip(frames, [0, 0.8, 1.6, 2.4, 3.2, 4.0]):
        f.pose = np.eye(4)
        f.pose[0, 3] = x
    velocities_from_poses(frames)
    assert np.allclose([f.velocity[0] for f in frames], 8.0)
    poses = np.array([f.pose for f in frames])
    track = PoseTrack(np.array([f.stamp_ns for f in frames]), poses)
    assert np.allclose([track.velocity(f.stamp_ns)[0] for f in frames], 8.0)
    # one sweep on its own: no neighbour near, no velocity to tell
    lone = [SensorFrame(0, None, np.eye(4)), SensorFrame(10 * S, None, np.eye(4))]
    velocities_from_poses(lone)
    assert np.array_equal(lone[0].velocity, np.zeros(3))


def test_no_return_points_at_the_sensor_are_dropped_and_counted(caplog):
    """ouster-ros writes a beam that saw nothing as (0, 0, 0), not NaN: 100 of 500 points sat on the antenna,
    inside every filter of the features."""
    from somv2v.io.scans import records
    rng = np.random.default_rng(0)
    pts = rng.uniform(-20, 20, (500, 3)).astype(np.float32)
    pts[::5] = 0.0
    pose = np.eye(4)
    pose[:3, 3] = (3.0, 4.0, 1.75)
    frames = {v: [SensorFrame(k * S // 10, pts.copy(), pose.copy(), np.zeros(3)) for k in range(3)] for v in ("A", "B")}
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        got = list(records(align(frames, 10.0, 0.025)))
    assert len(got) == 6 and all(len(r.points) == 400 for r in got)
    assert not (np.abs(got[0].points).sum(axis=1) == 0).any()
    assert "vehicle A: dropped 300 point(s) within 0.01 m of the sensor" in caplog.text


def test_an_empty_pointcloud2_without_fields_is_an_empty_scan():
    """A driver's default-constructed empty cloud (no fields at all) stopped the whole import: 'no field
    x/y/z in the PointCloud2 layout (fields: none)'."""
    from somv2v.io.pointcloud2 import xyz
    empty = {"fields": [], "width": 0, "height": 0, "point_step": 0, "row_step": 0, "is_bigendian": False,
             "data": b""}
    assert xyz(empty).shape == (0, 3)
    with pytest.raises(LogFormatError, match="no field x/y/z"):
        xyz(dict(empty, width=3, height=1))


def _ts(t_s, parent, child, xyz):
    h = NS(frame_id=parent, stamp=NS(sec=int(t_s), nanosec=int(round((t_s % 1) * 1e9))))
    tr = NS(translation=NS(x=xyz[0], y=xyz[1], z=xyz[2]), rotation=NS(x=0.0, y=0.0, z=0.0, w=1.0))
    return NS(child_frame_id=child, header=h, transform=tr)


def test_a_republished_tf_static_takes_the_newest_and_a_second_parent_is_refused(caplog):
    """A wrong mount latched first and the corrected one later: the first was used, 2 m off on every point
    (tf2 uses the newest). A frame whose parent changed kept the first parent, 5 m off."""
    from somv2v.io.rosbag import TfTree
    tf = TfTree()
    tf.add(_ts(0.0, "base_link", "lidar", (3.0, 0.0, 1.8)), static=True)
    tf.add(_ts(0.0, "base_link", "lidar", (1.0, 0.0, 1.8)), static=True)
    for k in range(10):
        tf.add(_ts(k / 10, "map", "base_link", (k / 10, 0.0, 0.0)), static=False)
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        tf.finish()
    assert np.allclose(tf.lookup("map", "lidar", int(0.5 * S))[:3, 3], [1.5, 0.0, 1.8])
    assert "sent 2 times with different values; the last is used" in caplog.text
    tf2 = TfTree()
    for k in range(10):
        tf2.add(_ts(k / 10, "map", "base_link", (k / 10, 0.0, 0.0)), static=False)
        tf2.add(_ts(k / 10, "base_link", "lidar", (1.0, 0.0, 1.8)), static=False)
        tf2.add(_ts(k / 10, "map" if k < 5 else "odom", "camera", (0.0, 0.0, 0.0)), static=False)   # reparented
    tf2.add(_ts(1.0, "odom", "base_link", (0.0, 0.0, 0.0)), static=False)
    tf2.finish()
    with pytest.raises(LogFormatError, match="frame 'base_link' has two parents, 'map' and then 'odom'"):
        tf2.lookup("map", "lidar", int(0.5 * S))
    # a frame off the sweep's chain with two parents (a camera) does not stop the import (the re-read)
    tf3 = TfTree()
    for k in range(10):
        tf3.add(_ts(k / 10, "map", "base_link", (k / 10, 0.0, 0.0)), static=False)
        tf3.add(_ts(k / 10, "map" if k < 5 else "odom", "camera", (0.0, 0.0, 0.0)), static=False)
    tf3.add(_ts(0.0, "base_link", "lidar", (1.0, 0.0, 1.8)), static=True)
    tf3.finish()
    assert np.allclose(tf3.lookup("map", "lidar", int(0.5 * S))[:3, 3], [1.5, 0.0, 1.8])


def test_free_running_lidars_out_of_phase_keep_their_frames():
    """Two 10 Hz LiDARs 30-70 ms apart had no tick within 25 ms of both (the clock sat on the later one's
    phase): the whole import was refused. A tick between them keeps every pair."""
    pts = np.zeros((1, 3), np.float32)
    for phase_ms in (30, 40, 45, 60, 70):
        a = [SensorFrame(k * S // 10, pts, np.eye(4)) for k in range(50)]
        b = [SensorFrame(k * S // 10 + phase_ms * 1_000_000, pts, np.eye(4)) for k in range(50)]
        r = align({"A": a, "B": b}, 10.0, 0.025)
        assert len(r.stamps_ns) >= 49, phase_ms
        for k, tick in enumerate(r.stamps_ns):
            assert abs(r.frames["A"][k].stamp_ns - tick) <= 25_000_000
            assert abs(r.frames["B"][k].stamp_ns - tick) <= 25_000_000
    # sensors in phase (the simulator's, a synchronised rig) keep their own stamps as the ticks
    a = [SensorFrame(7 + k * S // 10, pts, np.eye(4)) for k in range(20)]
    r = align({"A": a, "B": list(a)}, 10.0, 0.025)
    assert r.stamps_ns == [f.stamp_ns for f in a]


# ---- whole bags ----------------------------------------------------------------------------------------

ROS_MAP = "/Car1/points=Car1,/Car2/points=Car2"
ODOM_MAP = "/Car1/odom=Car1,/Car2/odom=Car2"


@pytest.fixture(scope="module")
def native():
    pytest.importorskip("rosbags")
    return fx.simulated(("Car1", "Car2"), 5)


def test_vehicles_posed_in_unrelated_frames_are_refused(tmp_path, native):
    """Odometry in car1/odom and car2/odom, or /tf trees of two roots, were put into one world, and
    --world-frame was ignored beside --odom: exit 0, empty stderr."""
    from runtime.bag_import import ImportOptions, import_log
    odom = fx.write_rosbag(tmp_path / "odom", native, 2, "mcap", "odom", world="{v}/odom")
    with pytest.raises(LogFormatError, match=r"posed in different frames \(Car1 in 'Car1/odom', Car2 in 'Car2/odom'\)"):
        import_log([str(odom)], tmp_path / "o.mcap", ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP))
    tf = fx.write_rosbag(tmp_path / "tf", native, 2, "mcap", "tf", world="{v}/map")
    with pytest.raises(LogFormatError, match="posed in different frames"):
        import_log([str(tf)], tmp_path / "o.mcap", ImportOptions(topic_map=ROS_MAP))
    same = fx.write_rosbag(tmp_path / "same", native, 2, "mcap", "odom")   # both in map
    with pytest.raises(LogFormatError, match="--world-frame 'odom', but the Odometry of Car1 is in 'map'"):
        import_log([str(same)], tmp_path / "o.mcap", ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP,
                                                                   world_frame="odom"))
    # a ROS 1 style leading slash names the same frame
    shared = fx.write_rosbag(tmp_path / "shared", native, 2, "mcap", "tf")
    r = import_log([str(shared)], tmp_path / "ok.mcap", ImportOptions(topic_map=ROS_MAP, world_frame="/map"))
    assert r["frames"] == 5


def test_an_odometry_twist_that_disagrees_with_its_poses_is_replaced_by_theirs(tmp_path, native, caplog):
    """A localiser's all-zero twist gave a moving car velocity 0 (and the wrong Doppler), silently."""
    from runtime.bag import read_bag
    from runtime.bag_import import ImportOptions, import_log
    import msgs
    speeds = {v: np.linalg.norm(native[v][0].velocity) for v in native}
    assert max(speeds.values()) > 0.5   # a moving car in the fixture (over the 0.5 m/s the check allows)
    bag = fx.write_rosbag(tmp_path / "zero", native, 2, "sqlite3", "odom", twist_scale=0.0)
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        import_log([str(bag)], tmp_path / "o.mcap", ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP))
    moving = max(speeds, key=speeds.get)
    assert f"the Odometry twist of {moving} disagrees with its poses" in caplog.text
    for m in (msgs.decode(x.payload) for x in read_bag(tmp_path / "o.mcap")):
        np.testing.assert_allclose(m.velocity, native[m.vehicle][m.snapshot - 1].velocity, atol=1e-6)
    caplog.clear()
    good = fx.write_rosbag(tmp_path / "good", native, 2, "sqlite3", "odom")
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        import_log([str(good)], tmp_path / "g.mcap", ImportOptions(topic_map=ROS_MAP, odom_map=ODOM_MAP))
    assert "disagrees" not in caplog.text


def test_a_bag_rosbags_cannot_open_is_refused_with_what_to_do(tmp_path, native):
    """A sqlite3 bag with one topic of a type the recorder lacked (encoding 'unknown') said only "KeyError:
    'unknown'"; a truncated or still-active recording named no way to mend it."""
    import shutil
    import sqlite3

    from runtime.bag_import import ImportOptions, import_log
    bag = fx.write_rosbag(tmp_path / "unk", native, 2, "sqlite3", "odom")
    db = sqlite3.connect(next(bag.glob("*.db3")))
    db.execute("update message_definitions set encoding='unknown', encoded_message_definition='' "
               "where topic_type='nav_msgs/msg/Odometry'")
    db.commit()
    db.close()
    opt = ImportOptions(topic_map=ROS_MAP)
    with pytest.raises(LogFormatError, match="stored as 'unknown'.*ros2 bag convert"):
        import_log([str(bag)], tmp_path / "o.mcap", opt)
    ros1 = fx.write_rosbag(tmp_path / "a.bag", native, 1, "bag", "tf")
    data = ros1.read_bytes()
    (tmp_path / "cut.bag").write_bytes(data[:len(data) // 2])
    shutil.copy(ros1, tmp_path / "a.bag.active")
    for p in (tmp_path / "cut.bag", tmp_path / "a.bag.active"):
        with pytest.raises(LogFormatError, match="unfinished recording.*`rosbag reindex`"):
            import_log([str(p)], tmp_path / "o.mcap", opt)
    ros2 = fx.write_rosbag(tmp_path / "m", native, 2, "mcap", "tf")
    f = next(ros2.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[:f.stat().st_size // 2])
    with pytest.raises(LogFormatError, match="`ros2 bag reindex`"):
        import_log([str(ros2)], tmp_path / "o.mcap", opt)


def test_pcap_packets_cut_short_are_counted(tmp_path, caplog):
    """A capture whose snap length cut some data packets: the decoder skips them, 768 points a sweep were
    missing, and nothing said so."""
    pytest.importorskip("velodyne_decoder")
    import dpkt

    from somv2v.io.frames import yaw_pose
    from somv2v.io.pcap import read
    good = fx.write_vlp16_pcap(tmp_path / "good.pcap", revolutions=3.5)
    packets = list(dpkt.pcap.Reader(open(good, "rb")))
    with open(tmp_path / "snap.pcap", "wb") as f:
        w = dpkt.pcap.Writer(f, snaplen=300)
        for k, (ts, buf) in enumerate(packets):
            w.writepkt(buf[:300] if k % 50 == 25 else buf, ts=ts)
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        read(good, fixed_pose=yaw_pose(0, 0, 1.8, 0))
        assert "shorter than a Velodyne packet" not in caplog.text
        read(tmp_path / "snap.pcap", fixed_pose=yaw_pose(0, 0, 1.8, 0))
    cut = sum(1 for k in range(len(packets)) if k % 50 == 25)
    assert f"{cut} of {len(packets)} data packets are shorter than a Velodyne packet" in caplog.text


def test_each_vehicles_own_bag_is_imported_with_its_topics(tmp_path, native, caplog):
    """Each car records its own bag, with the same topic names: `a.bag=Car1 b.bag=Car2` was refused ('vehicle
    Car1 comes from two inputs'), the =Vehicle of a bag ignored and --map applied to both."""
    from runtime.bag import read_bag
    from runtime.bag_import import ImportOptions, import_log
    import msgs
    for poses, odom in (("odom", "/car/odom"), ("tf", None)):
        a = fx.write_rosbag(tmp_path / f"a_{poses}", {"car": native["Car1"]}, 2, "mcap", poses, odom_mount_on_tf=True)
        b = fx.write_rosbag(tmp_path / f"b_{poses}", {"car": native["Car2"]}, 2, "sqlite3", poses,
                            odom_mount_on_tf=True)
        out = tmp_path / f"{poses}.mcap"
        with caplog.at_level(logging.WARNING, logger="somv2v.io"):
            r = import_log([f"{a}=Car1", f"{b}=Car2"], out, ImportOptions(topic_map="/car/points", odom_map=odom))
        assert r["vehicles"] == ["Car1", "Car2"] and r["frames"] == 5
        assert "2 bags: their vehicles' poses in 'map' are taken as one world" in caplog.text
        for m in (msgs.decode(x.payload) for x in read_bag(out)):
            s = native[m.vehicle][m.snapshot - 1]
            assert np.array_equal(m.points, s.points)
            np.testing.assert_allclose(m.pose[:3], s.pose[:3], atol=1e-9)
    # the bags' frames must be one world too: each bag alone was checked, and car1/odom + car2/odom passed
    a = fx.write_rosbag(tmp_path / "a_own", {"car": native["Car1"]}, 2, "mcap", "odom", odom_mount_on_tf=True,
                        world="car1/odom")
    b = fx.write_rosbag(tmp_path / "b_own", {"car": native["Car2"]}, 2, "mcap", "odom", odom_mount_on_tf=True,
                        world="car2/odom")
    with pytest.raises(LogFormatError, match=r"2 bags: the vehicles are posed in different frames \(Car1 in "
                                             r"'car1/odom', Car2 in 'car2/odom'\)"):
        import_log([f"{a}=Car1", f"{b}=Car2"], tmp_path / "x.mcap", ImportOptions(topic_map="/car/points",
                                                                                 odom_map="/car/odom"))
    # a bare topic belongs to per-vehicle bags; a vehicle's bag needs a topic for it
    shared = fx.write_rosbag(tmp_path / "shared", native, 2, "mcap", "tf")
    with pytest.raises(LogFormatError, match="a bare /topic is for one bag a vehicle"):
        import_log([str(shared)], tmp_path / "x.mcap", ImportOptions(topic_map="/Car1/points"))
    with pytest.raises(LogFormatError, match="--map names no LiDAR topic for Car3's bag"):
        import_log([f"{shared}=Car3"], tmp_path / "x.mcap", ImportOptions(topic_map=ROS_MAP))


def test_a_right_twist_of_a_jittery_high_rate_odometry_is_kept(caplog):
    """The re-read of the change: a parked car at 100 Hz with 1 cm position jitter and a zero twist; sample to
    sample the poses read 0.5-1 m/s, and the right twist was replaced by that noise."""
    from somv2v.io.rosbag import _check_twist
    rng = np.random.default_rng(0)
    for rate, speed in ((100, 0.0), (50, 0.0), (100, 8.0), (10, 8.0)):
        t = np.arange(0, 10, 1 / rate)
        poses = np.tile(np.eye(4), (len(t), 1, 1))
        poses[:, :3, 3] = rng.normal(0, 0.01, (len(t), 3))   # 1 cm of jitter on each axis
        poses[:, 0, 3] += speed * t
        vel = np.zeros((len(t), 3))
        vel[:, 0] = speed
        track = PoseTrack((t * S).round().astype(np.int64), poses, vel.copy())
        _check_twist("bag", "Car1", track)
        assert track.velocities is not None, (rate, speed)
        zero = PoseTrack((t * S).round().astype(np.int64), poses, np.zeros((len(t), 3)))
        _check_twist("bag", "Car1", zero)
        assert (zero.velocities is None) == (speed > 0), (rate, speed)   # a zero twist of a moving car goes
