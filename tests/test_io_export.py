"""`somv2v bag export`: --foxglove decodes with mcap + the Foxglove protobuf schemas it carries; --ros2 reads
back with rosbags' AnyReader (the somv2v_msgs definitions travel in the bag) and re-imports to the same scans."""
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("foxglove")

import msgs  # noqa: E402
from msgs import examples  # noqa: E402

from runtime.bag import BagWriter, read_bag  # noqa: E402
from runtime.bag_export import export_foxglove, export_ros2  # noqa: E402

from . import io_fixtures as fx  # noqa: E402

LINKS = ["Car1-Car2", "Car2-Car1"]


@pytest.fixture(scope="module")
def full_bag(tmp_path_factory):
    """Scans + density + scatterers + channel of 4 frames, as `bag record` of the live graph would hold."""
    from nodes.lidar_sim import to_msg
    from runtime.offline import process_scans
    nat = fx.simulated(("Car1", "Car2"), 4)
    path = tmp_path_factory.mktemp("export") / "full.mcap"
    rows = list(process_scans([to_msg(s, k) for v in nat for k, s in enumerate(nat[v])], LINKS))
    with BagWriter(path) as w:
        for t, m in rows:
            w.write_message(t, m)
    return path, rows


def test_foxglove_mcap_decodes_with_its_protobuf_schemas(tmp_path, full_bag):
    from mcap.reader import make_reader

    from somv2v.view.decode import read_mcap
    bag, rows = full_bag
    out = tmp_path / "view.mcap"
    export_foxglove(bag, out)
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: s.encoding for s in summary.schemas.values()}
    assert schemas == {"foxglove.PointCloud": "protobuf", "foxglove.FrameTransforms": "protobuf",
                       "foxglove.SceneUpdate": "protobuf", "somv2v.LinkSummary": "jsonschema"}
    got = {}
    for topic, name, t, m in read_mcap(out):
        got.setdefault(topic, []).append((t, m))
    src = {}
    for topic, m in rows:
        src.setdefault(topic, []).append(m)
    # clouds: every point, in the vehicle frame
    for (t, pc), scan in zip(got["/Car1/points"], src["/Car1/lidar"]):
        assert t == scan.header.stamp_ns and pc.frame_id == "Car1"
        assert np.array_equal(np.frombuffer(pc.data, np.float32).reshape(-1, 3), scan.points)
    # transforms: the scan poses
    tf = [tr for _, m in got["/tf"] for tr in m.transforms if tr.child_frame_id == "Car2"]
    for tr, scan in zip(tf, src["/Car2/lidar"]):
        assert np.allclose([tr.translation.x, tr.translation.y, tr.translation.z], scan.pose[:3])
        assert np.isclose(2 * np.arctan2(tr.rotation.z, tr.rotation.w), scan.pose[3])
    # link scenes: the sampled scatterers, coloured by class
    from somv2v.view.scene import CLASS_COLORS
    for (_, su), scat in zip(got["/links/Car1-Car2/scene"], src["/links/Car1-Car2/scatterers"]):
        sph = next(e for e in su.entities if e.id == "Car1-Car2/scatterers").spheres
        assert len(sph) == len(scat.scatterers)
        for s, p, c in zip(sph, scat.scatterers, scat.scatterer_class):
            assert np.allclose([s.pose.position.x, s.pose.position.y, s.pose.position.z], p, atol=1e-5)
            assert np.allclose([s.color.r, s.color.g, s.color.b], CLASS_COLORS[int(c)][:3])
        dens = next(e for e in su.entities if e.id == "Car1-Car2/density")
        assert len(dens.cubes) == int((scat.density > 0).sum())
    # summaries: the ChannelState's numbers
    for (_, js), st in zip(got["/links/Car2-Car1/summary"], src["/links/Car2-Car1/channel"]):
        assert js["n_paths"] == len(st.delay_s) and js["latency_ms"] is None   # not recorded live: no latency
        assert np.isclose(js["rms_delay_spread_ns"], st.summary["rms_delay_spread_s"] * 1e9)
        assert np.isclose(js["path_gain_db"], st.summary["path_gain_db"])
        k = st.summary["k_factor_db"]
        assert js["k_factor_db"] == (None if not np.isfinite(k) else pytest.approx(k))
    assert len(got["/scene/vehicles"]) == 4


def test_ros2_export_reads_back_with_anyreader(tmp_path, full_bag):
    from rosbags.highlevel import AnyReader
    bag, rows = full_bag
    out = tmp_path / "ros2"
    export_ros2(bag, out)
    src = {}
    for topic, m in rows:
        src.setdefault(topic, []).append(m)
    got = {}
    with AnyReader([out]) as r:        # no somv2v types registered here: they come from the bag
        types = {c.topic: c.msgtype for c in r.connections}
        for c, t, raw in r.messages():
            got.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    assert types["/links/Car1-Car2/channel"] == "somv2v_msgs/msg/ChannelState"
    assert types["/links/Car1-Car2/scatterers"] == "somv2v_msgs/msg/ScattererMap"
    assert types["/Car1/points"] == "sensor_msgs/msg/PointCloud2"
    for a, b in zip(got["/links/Car1-Car2/channel"], src["/links/Car1-Car2/channel"]):
        assert np.array_equal(a.delay_s, b.delay_s) and np.array_equal(a.kind, b.kind)
        assert np.array_equal(a.gain_re + 1j * a.gain_im, b.gain.astype(np.complex64))
        assert a.path_gain_db == b.summary["path_gain_db"] and a.link == "Car1-Car2"
        assert [s.vehicle for s in a.sources] == ["Car1", "Car2"]
    for a, b in zip(got["/links/Car2-Car1/scatterers"], src["/links/Car2-Car1/scatterers"]):
        assert np.array_equal(a.density.reshape(a.grid, a.grid), b.density)
        assert np.array_equal(a.scatterers.reshape(-1, 3), b.scatterers)
        assert np.array_equal(a.scatterer_class, b.scatterer_class)
        assert np.array_equal(a.features.reshape(3, a.feature_grid, a.feature_grid), b.features)


def test_ros2_export_reimports_to_the_same_scans(tmp_path, full_bag):
    from runtime.bag_import import ImportOptions, import_log
    bag, rows = full_bag
    export_ros2(bag, tmp_path / "ros2", storage="sqlite3")
    import_log([str(tmp_path / "ros2")], tmp_path / "back.mcap",
               ImportOptions(topic_map="/Car1/points=Car1,/Car2/points=Car2", odom_map="/Car1/odom=Car1,/Car2/odom=Car2"))
    back = [msgs.decode(m.payload) for m in read_bag(tmp_path / "back.mcap")]
    orig = {(m.vehicle, m.header.stamp_ns): m for t, m in rows if t.endswith("/lidar")}
    assert len(back) == len(orig)
    for m in back:
        o = orig[(m.vehicle, m.header.stamp_ns)]
        assert np.array_equal(m.points, o.points)
        assert np.allclose(m.pose, o.pose, atol=1e-12) and np.allclose(m.velocity, o.velocity, atol=1e-12)


def test_export_bad_input_is_one_line(tmp_path, full_bag):
    (tmp_path / "exists").mkdir()
    for args, want in [(["nothing.mcap", "--foxglove", tmp_path / "o.mcap"], "no such file"),
                       ([full_bag[0], "--ros2", tmp_path / "exists"], "exists")]:
        r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "export", *map(str, args)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and want in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o.mcap").exists()


def test_view_figure_renders_from_the_exported_mcap_alone(tmp_path, full_bag):
    from somv2v.view.figure import render
    export_foxglove(full_bag[0], tmp_path / "view.mcap")
    out = render(tmp_path / "view.mcap", tmp_path / "view.png", "Car1-Car2")
    assert out.stat().st_size > 20_000


def test_foxglove_export_streams_the_bag_instead_of_holding_it(tmp_path):
    """A probe (21st session): the export decoded every message of the bag into one list before writing (about
    3x the bag in memory: a 10-minute recording of six LiDARs is ~7 GB). Now two streaming passes: the peak of
    Python/numpy memory stays a small part of a 40 MB bag."""
    import tracemalloc
    bag = tmp_path / "big.mcap"
    with BagWriter(bag, compression="none") as w:
        for k in range(100):      # 100 scans of 30,000 points: 0.4 MB each
            w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=k, n_points=30_000,
                                                                     stamp_ns=(k + 1) * 100_000_000))
    size = bag.stat().st_size
    assert size > 35e6
    tracemalloc.start()
    try:
        counts = export_foxglove(bag, tmp_path / "view.mcap", max_points=1000)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sum(counts.values()) > 0
    assert peak < size / 4, f"peak {peak / 1e6:.1f} MB for a {size / 1e6:.1f} MB bag"
