"""Review (Foxglove view / bag export): `somv2v bag export --foxglove | --ros2` on edge-case bags."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("rosbags")

from msgs import examples  # noqa: E402
from runtime.bag import BagWriter  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def export(*args):
    return subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "export", *map(str, args)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)


def one_line_refusal(r):
    return r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_foxglove_export_of_a_zero_size_density_map_is_not_a_traceback(tmp_path):
    """A ScattererMap with a 0 x 0 density grid (valid on the wire: S has no minimum) made scene.link_scene
    divide by zero: `bag export --foxglove` stopped with a ZeroDivisionError traceback. It should skip (and
    count) the map, as the live node's docs promise for what the view cannot build, or refuse in one line."""
    bag = tmp_path / "s0.mcap"
    m = examples.scatterer_map("Car1-Car2", grid=4, n_scat=0)
    m.density = np.zeros((0, 0), np.float32)
    with BagWriter(bag) as w:
        w.write_message("/Car1/lidar", examples.lidar_scan("Car1", n_points=10, stamp_ns=0))
        w.write_message("/links/Car1-Car2/density", m)
    r = export(bag, "--foxglove", tmp_path / "out.mcap")
    assert "Traceback" not in r.stderr, r.stderr[-800:]
    assert r.returncode == 0 or one_line_refusal(r), r.stderr


@pytest.mark.parametrize("kind", ["--foxglove", "--ros2"])
def test_export_of_stamps_past_the_targets_time_range_is_one_line(tmp_path, kind):
    """stamp_ns is any int64 >= 0 on the wire (msgs/README.md). ROS 2's builtin_interfaces/Time has an int32 sec
    (to 2038) and Foxglove's Timestamp a uint32 sec (to 2106): a bag stamped 2**62 ns stopped both exports with a
    traceback (struct.error / OverflowError) instead of one line that says which stamp cannot be written."""
    bag = tmp_path / "late.mcap"
    with BagWriter(bag) as w:
        for k in range(2):
            w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=k, n_points=10,
                                                                stamp_ns=2**62 + k * 100_000_000))
    out = tmp_path / ("out.mcap" if kind == "--foxglove" else "out_ros2")
    r = export(bag, kind, out)
    assert one_line_refusal(r), r.stderr[-800:]
    assert not out.exists()


def test_export_says_it_left_out_malformed_messages(tmp_path):
    """A bag holding malformed messages (3 of 6 here): both exports drop them without a word (runtime/bag_export.py
    _messages counts them in `bad` and never reports it) and exit 0, so the output looks like the whole bag."""
    bag = tmp_path / "bad.mcap"
    with BagWriter(bag) as w:
        for k in range(6):
            s = examples.lidar_scan("Car1", seq=k, n_points=20, stamp_ns=(k + 1) * 100_000_000)
            if k % 2:
                w.write("/Car1/lidar", "LidarScan", b"\x81\xa1x\x01", s.header.stamp_ns, s.header.stamp_ns, k)
            else:
                w.write_message("/Car1/lidar", s)
    for kind, out in (("--foxglove", tmp_path / "o.mcap"), ("--ros2", tmp_path / "o_ros2")):
        r = export(bag, kind, out)
        assert r.returncode == 0, r.stderr
        said = (r.stdout + r.stderr).lower()
        assert "3" in said and ("malformed" in said or "skipped" in said or "left out" in said), \
            f"{kind}: nothing says 3 of the 6 messages were not exported:\n{r.stdout}{r.stderr}"


def test_foxglove_export_given_an_empty_output_name_is_one_line(tmp_path):
    """`--foxglove ''`: the empty name is falsy, so _export passes `args.foxglove or args.ros2` = None to
    refuse_same_file: a TypeError traceback."""
    bag = tmp_path / "a.mcap"
    with BagWriter(bag) as w:
        w.write_message("/Car1/lidar", examples.lidar_scan("Car1", n_points=10))
    r = export(bag, "--foxglove", "")
    assert one_line_refusal(r), r.stderr[-800:]


def _scene_vehicles(path):
    from somv2v.view.decode import read_mcap
    return [m for topic, _, _, m in read_mcap(path, topics=["/scene/vehicles"])]


def test_vehicles_scene_of_two_free_running_sensors(tmp_path):
    """Two LiDARs, each stamping its own sweep, 7 ms apart: scar pairs them into frames (sync_tolerance_ms, 25 ms,
    since the 31st session), but ViewPublisher.frame_done wants every vehicle's newest stamp *equal*, so
    /scene/vehicles (the vehicles' boxes, names and the link lines) is never written (0 of 10 frames)."""
    bag = tmp_path / "free.mcap"
    with BagWriter(bag) as w:
        for k in range(10):
            t = (k + 1) * 100_000_000
            w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=k, n_points=20, stamp_ns=t))
            w.write_message("/Car2/lidar", examples.lidar_scan("Car2", seq=k, n_points=20, stamp_ns=t + 7_000_000))
    from runtime.bag_export import export_foxglove
    export_foxglove(bag, tmp_path / "view.mcap")
    assert len(_scene_vehicles(tmp_path / "view.mcap")) >= 9


def test_vehicles_scene_goes_on_while_one_vehicle_is_gone(tmp_path):
    """Car2 sends no scan for frames 4-7 (a dead sensor, a vehicle that left): the view writes no /scene/vehicles
    at all then, so Car1's box and name vanish too (lifetime 1 s) until Car2 comes back. In the live node, whose
    vehicles are the scenario's links' (bag_view.yaml's default links: all = Car1 ... Car6), a bag of two cars
    never gets a vehicles scene."""
    bag = tmp_path / "gone.mcap"
    with BagWriter(bag) as w:
        for k in range(10):
            t = (k + 1) * 100_000_000
            w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=k, n_points=20, stamp_ns=t))
            if not 4 <= k < 8:
                w.write_message("/Car2/lidar", examples.lidar_scan("Car2", seq=k, n_points=20, stamp_ns=t))
    from runtime.bag_export import export_foxglove
    export_foxglove(bag, tmp_path / "view.mcap")
    scenes = _scene_vehicles(tmp_path / "view.mcap")
    shown = [sorted(e.id for e in s.entities if e.id.startswith("vehicle/")) for s in scenes]
    assert sum("vehicle/Car1" in ids for ids in shown) == 10, shown


def test_ros2_export_of_an_n_valid_out_of_uint32_is_one_line(tmp_path):
    """ScattererMap.n_valid is a wire int (signed 64-bit); somv2v_msgs/ScattererMap has `uint32 n_valid`. A map
    with n_valid = -1 stopped `bag export --ros2` with a struct.error traceback from rosbags' serialize_cdr."""
    bag = tmp_path / "nv.mcap"
    m = examples.scatterer_map("Car1-Car2")
    m.n_valid = -1
    with BagWriter(bag) as w:
        w.write_message("/links/Car1-Car2/density", m)
    r = export(bag, "--ros2", tmp_path / "out_ros2")
    assert "Traceback" not in r.stderr, r.stderr[-800:]
    assert r.returncode == 0 or one_line_refusal(r), r.stderr
