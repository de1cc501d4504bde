"""Which pose row belongs to which sweep file, and poses the graph will take (a client probe, 21st session):
unpadded names (`10.pcd` sorted third, taking the third row's pose and time), a missing file (every later sweep
took its neighbour's pose), KITTI files paired by position instead of their number, and geo-referenced poses
imported into a bag whose every scan the scar node then rejected. Each of these exited 0 before."""
import numpy as np
import pytest

from somv2v.io.errors import LogFormatError
from somv2v.io.folder import read_folder
from somv2v.io.sequence import natural_sorted


def _folder(d, names, x0=0.0, extra_rows=0, file_column=False):
    d.mkdir()
    rows = ["file,t,x,y,z,yaw" if file_column else "t,x,y,z,yaw"]
    for i, name in enumerate(names):
        pts = np.c_[np.full(20, 5.0), np.linspace(-2, 2, 20), np.linspace(0, 1, 20)]
        np.savetxt(d / name, pts)
        rows.append((f"{name}," if file_column else "") + f"{i * 0.1},{x0 + 2.0 * i},0,1.8,0")
    for k in range(extra_rows):
        rows.append((f"gone{k}.txt," if file_column else "") + f"{(len(names) + k) * 0.1},{x0 + 2.0 * (len(names) + k)},0,1.8,0")
    (d / "poses.csv").write_text("\n".join(rows) + "\n")
    return d


def test_names_sort_with_their_numbers_as_numbers(tmp_path):
    names = ["10.pcd", "2.pcd", "1.pcd", "scan_9.bin", "scan_10.bin", "00003.pcd"]
    assert [p.name for p in natural_sorted(tmp_path / n for n in names)] == \
        ["1.pcd", "2.pcd", "00003.pcd", "10.pcd", "scan_9.bin", "scan_10.bin"]


def test_unpadded_file_names_take_their_own_rows(tmp_path):
    d = _folder(tmp_path / "f", [f"{i}.txt" for i in range(12)])
    frames = read_folder(d)
    assert [f.source.rsplit("/", 1)[-1] for f in frames] == [f"{i}.txt" for i in range(12)]
    assert [f.pose[0, 3] for f in frames] == [2.0 * i for i in range(12)]   # was 0, 2, 20, 22, ..., 18


def test_more_rows_than_files_without_a_file_column_is_one_error(tmp_path):
    names = [f"{i:03d}.txt" for i in range(6)]
    d = _folder(tmp_path / "f", names, extra_rows=1)
    with pytest.raises(LogFormatError, match="7 poses for 6 point-cloud files .a missing file.*add one"):
        read_folder(d)
    d2 = _folder(tmp_path / "g", names, extra_rows=1, file_column=True)   # named rows may be more
    assert len(read_folder(d2)) == 6


def test_a_kitti_raw_file_missing_keeps_the_others_on_their_own_rows(tmp_path):
    from tests import io_fixtures as fx
    from somv2v.io.kitti import read_raw
    scans = fx.simulated(("Car1",), 5)["Car1"]
    d = fx.write_kitti_raw(tmp_path, scans)
    whole = read_raw(d)
    (d / "velodyne_points" / "data" / f"{2:010d}.bin").unlink()
    kept = read_raw(d)
    assert [f.stamp_ns for f in kept] == [whole[i].stamp_ns for i in (0, 1, 3, 4)]
    assert np.allclose(kept[2].pose, whole[3].pose)
    (d / "velodyne_points" / "data" / "scan.bin").write_bytes(bytes(16))
    with pytest.raises(LogFormatError, match="not a KITTI frame name"):
        read_raw(d)


def test_geo_referenced_poses_need_an_origin_and_say_so(tmp_path):
    from runtime.bag_import import ImportOptions, import_log
    d = _folder(tmp_path / "utm", [f"{i:03d}.txt" for i in range(4)], x0=512_345.0)
    with pytest.raises(LogFormatError, match="512.3 km from the world origin.*--origin first"):
        import_log([f"{d}=Car1"], tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()
    r = import_log([f"{d}=Car1"], tmp_path / "o.mcap", ImportOptions(origin="first"))
    assert r["scans"] == 4


@pytest.mark.parametrize("poses", ["tf", "odom"])
def test_sweeps_before_the_first_pose_are_dropped_with_a_warning(tmp_path, caplog, poses):
    """A /tf (or odometry) that starts a second after the first clouds stopped the whole import."""
    pytest.importorskip("rosbags")
    import logging

    from runtime.bag import read_bag
    from runtime.bag_import import ImportOptions, import_log
    from tests import io_fixtures as fx
    scans = fx.simulated(("Car1",), 20)
    bag = fx.write_rosbag(tmp_path / "late", scans, 2, "sqlite3", poses, poses_from=12)
    opt = ImportOptions(topic_map={"/Car1/points": "Car1"}, odom_map={"/Car1/odom": "Car1"} if poses == "odom" else None)
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        r = import_log([str(bag)], tmp_path / "o.mcap", opt)
    assert "dropped" in caplog.text and "before its first pose" in caplog.text
    got = list(read_bag(tmp_path / "o.mcap"))
    assert 0 < r["scans"] == len(got) < 20      # the sweeps from about the first pose on (0.5 s of reach)
    if poses == "odom":   # no pose at all is still an error (with /tf_static alone the sensor stands at its mount)
        bag2 = fx.write_rosbag(tmp_path / "none", scans, 2, "sqlite3", poses, poses_from=20)
        with pytest.raises(LogFormatError):
            import_log([str(bag2)], tmp_path / "o2.mcap", opt)


def test_a_vehicle_name_in_no_shipped_scenario_is_warned_about(tmp_path, capsys):
    """`bag import DIR=car1` was taken without a word, and its scans then paired with no link (Car1 is the name)."""
    from runtime.cli import main as cli_main
    d = _folder(tmp_path / "f", [f"{i:03d}.txt" for i in range(3)])
    assert cli_main(["bag", "import", f"{d}=car1", "-o", str(tmp_path / "a.mcap")]) == 0
    err = capsys.readouterr().err
    assert "car1: in no shipped scenario" in err and "case-sensitive" in err, err
    assert cli_main(["bag", "import", f"{d}=Car1", "-o", str(tmp_path / "b.mcap")]) == 0
    assert "no shipped scenario" not in capsys.readouterr().err


def test_decimal_times_in_names_sort_as_decimals(tmp_path):
    names = ["1700000000.5.pcd", "1700000000.25.pcd", "1700000000.0.pcd", "1700000001.1.pcd"]
    assert [p.name for p in natural_sorted(tmp_path / n for n in names)] == \
        ["1700000000.0.pcd", "1700000000.25.pcd", "1700000000.5.pcd", "1700000001.1.pcd"]


def test_one_odd_pose_row_does_not_refuse_the_whole_log(tmp_path):
    """Review: the reach check took the graph's speed limit too, so one GNSS row 40 m off (a differentiated speed
    over 150 m/s) refused the whole import; that scan is scar's to reject."""
    from runtime.bag_import import import_log
    d = _folder(tmp_path / "f", [f"{i:03d}.txt" for i in range(6)])
    rows = (d / "poses.csv").read_text().splitlines()
    t, x, y, z, yaw = rows[3].split(",")
    rows[3] = ",".join([t, str(float(x) + 40.0), y, z, yaw])
    (d / "poses.csv").write_text("\n".join(rows) + "\n")
    assert import_log([f"{d}=Car1"], tmp_path / "o.mcap")["scans"] == 6


def test_sim_and_import_replace_an_existing_bag_only_with_force(tmp_path, capsys):
    """`bag sim OUT` and `bag import ... -o OUT` replaced an earlier bag without a word (a bag probe, 21st session),
    while `bag export --foxglove` and `bag recover` already asked for --force."""
    from runtime.cli import main as cli_main
    from tests.test_bad_input_cli import one_line_error
    d = _folder(tmp_path / "f", [f"{i:03d}.txt" for i in range(3)])
    out = tmp_path / "kept.mcap"
    out.write_bytes(b"an earlier bag")
    one_line_error(capsys, ["bag", "import", f"{d}=Car1", "-o", str(out)], "exists; pass --force")
    one_line_error(capsys, ["bag", "sim", "--seconds", "0.2", str(out)], "exists; pass --force")
    assert out.read_bytes() == b"an earlier bag"
    assert cli_main(["bag", "import", f"{d}=Car1", "-o", str(out), "--force"]) == 0
    first = out.read_bytes()
    assert first != b"an earlier bag"
    assert cli_main(["bag", "sim", "--seconds", "0.2", str(out), "--force"]) == 0
    assert out.read_bytes() != first


def test_a_pose_table_with_an_unknown_time_column_stops_and_other_unknown_columns_are_warned_about(tmp_path, caplog):
    """A logs probe (22nd session): a `timestamp` column (the usual name) was dropped without a word, so a 20 Hz
    log was put at 10 Hz (velocities halved); `stamp_ns` was parsed as float64 (epoch ns rounded by ~256 ns)."""
    import logging

    from somv2v.io.errors import LogFormatError
    from somv2v.io.folder import read_folder
    d = _folder(tmp_path / "f", [f"{i:03d}.txt" for i in range(3)])
    text = (d / "poses.csv").read_text()
    (d / "poses.csv").write_text(text.replace("t,x,y,z,yaw", "timestamp,x,y,z,yaw"))
    with pytest.raises(LogFormatError, match="'timestamp' looks like a time"):
        read_folder(d)
    (d / "poses.csv").write_text(text.replace("t,x,y,z,yaw", "t,x,y,z,yaw,speed").replace("\n", ",3\n")
                                 .replace("yaw,speed,3", "yaw,speed"))
    with caplog.at_level(logging.WARNING, logger="somv2v.io"):
        assert len(read_folder(d)) == 3
    assert "speed" in caplog.text and "not used" in caplog.text
    base = 1_700_000_000_123_456_789
    rows = ["stamp_ns,x,y,z,yaw"] + [f"{base + i * 100_000_001},{2.0 * i},0,1.8,0" for i in range(3)]
    (d / "poses.csv").write_text("\n".join(rows) + "\n")
    assert [f.stamp_ns for f in read_folder(d)] == [base + i * 100_000_001 for i in range(3)]


def test_a_lone_mcap_without_its_metadata_yaml_is_named_for_what_it_is(tmp_path):
    from runtime.bag_import import detect_format
    from somv2v.io.errors import LogFormatError
    f = tmp_path / "rosbag2_0.mcap"
    f.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(LogFormatError, match="without the metadata.yaml"):
        detect_format(f)


def test_an_imported_vehicle_name_follows_the_scenario_rule(tmp_path, capsys):
    from tests.test_bad_input_cli import one_line_error
    d = _folder(tmp_path / "f", [f"{i:03d}.txt" for i in range(3)])
    one_line_error(capsys, ["bag", "import", f"{d}=car-a", "-o", str(tmp_path / "a.mcap")], "letters, digits and _")
