"""Bad files and parameters stop a command with one line (a probe of the CLI, twentieth session). Each case here
was a traceback, a several-line error, a silent acceptance or a wrong report before."""
import subprocess
import sys
from pathlib import Path

import pytest

from runtime.cli import main as cli_main
from tests.test_bad_input_cli import one_line_error

ROOT = Path(__file__).resolve().parent.parent


def test_a_parameter_that_is_not_yaml_is_one_line(capsys):
    one_line_error(capsys, ["launch", "--check", str(ROOT / "launch/crossroad.yaml"), "lidar_sim.vtd:={a: b"],
                   "not valid YAML at column")


def test_a_launch_delay_that_is_not_finite_is_refused(capsys, tmp_path):
    p = tmp_path / "l.yaml"
    p.write_text("nodes:\n  - node: lidar_sim\n    respawn: true\n    respawn_delay: .nan\n")
    one_line_error(capsys, ["launch", "--check", str(p)], "respawn_delay", "finite")


@pytest.mark.parametrize("argv,needle", [
    (["--seconds", "inf"], "finite number > 0"),
    (["--seconds", "0.2", "--first-snapshot", "1501"], "snapshot 1501 is outside"),
])
def test_bag_sim_refuses_an_endless_or_empty_bag(capsys, tmp_path, argv, needle):
    one_line_error(capsys, ["bag", "sim", *argv, str(tmp_path / "s.mcap")], needle)
    assert not (tmp_path / "s.mcap").exists()


@pytest.mark.parametrize("out,needle", [("x.txt", "a figure is written as"), ("adir", "is a directory")])
def test_scenario_show_refuses_what_it_cannot_write(capsys, tmp_path, out, needle):
    (tmp_path / "adir").mkdir()
    one_line_error(capsys, ["scenario", "show", str(ROOT / "somv2v/data/crossroad.yaml"), "--out",
                            str(tmp_path / out)], needle)


def test_scenario_show_prints_the_file_it_wrote(capsys, tmp_path):
    assert cli_main(["scenario", "show", str(ROOT / "somv2v/data/crossroad.yaml"), "--out",
                     str(tmp_path / "plot")]) == 0
    assert f"wrote {tmp_path / 'plot.png'}" in capsys.readouterr().out and (tmp_path / "plot.png").is_file()


@pytest.mark.parametrize("argv,needle", [(["--windows", "0"], "--windows 0"), (["--dt", "nan"], "--dt nan"),
                                         (["--dt", "-1"], "--dt -1")])
def test_channel_validate_refuses_bad_windows_and_steps(capsys, tmp_path, argv, needle):
    one_line_error(capsys, ["channel", "validate", "--data", str(tmp_path), *argv], needle)


@pytest.mark.parametrize("links", ["bogus", "[]", "[Foo-Bar]"])
def test_the_channel_node_refuses_links_that_are_not_the_scenarios(links):
    r = subprocess.run([sys.executable, "-m", "runtime.runner", "channel", f"links:={links}"], capture_output=True,
                       text=True, timeout=120, cwd=ROOT)
    assert r.returncode != 0 and "Traceback" not in r.stderr and "links" in r.stderr, r.stderr


def test_train_refuses_what_torch_would_refuse_with_a_traceback(capsys, tmp_path):
    pytest.importorskip("torch")
    base = ["train", "--data", str(tmp_path), "--vtd", "low", "--epochs", "1"]
    one_line_error(capsys, base + ["--lr", "nan"], "--lr nan")
    one_line_error(capsys, base + ["--weight-decay", "-1"], "--weight-decay")
    one_line_error(capsys, base + ["--milestones", "abc"], "--milestones")
    one_line_error(capsys, base + ["--threads", "-1"], "--threads")
    one_line_error(capsys, base + ["--device", "tpu"], "--device")
    one_line_error(capsys, base + ["--point-aug", "prob=5"], "at most 1")
    import torch
    if not torch.cuda.is_available():
        one_line_error(capsys, base + ["--device", "cuda"], "no CUDA")


def test_a_ros2_export_to_sqlite3_writes_sqlite3(capsys, tmp_path):
    pytest.importorskip("rosbags")
    bag = tmp_path / "s.mcap"
    assert cli_main(["bag", "sim", "--seconds", "0.2", str(bag)]) == 0
    out = tmp_path / "r2"
    assert cli_main(["bag", "export", "--ros2", str(out), "--storage", "sqlite3", str(bag)]) == 0
    assert list(out.glob("*.db3")) and not list(out.glob("*.mcap"))
    assert "storage_identifier: sqlite3" in (out / "metadata.yaml").read_text()


def test_the_recorder_takes_a_relative_topic_as_ros_does_and_says_when_one_has_no_publisher(bus, tmp_path, caplog):
    """`bag record Car1/lidar` (no leading slash) recorded nothing, forever, without a word."""
    import logging
    import threading
    import time

    from msgs import examples
    from nodes import recorder
    from runtime.bag import iter_bag
    from runtime.transport import Node
    src = Node("src")
    pub = src.advertise("/Car1/lidar", "LidarScan")
    for _ in range(10):           # the master hears of the publisher first
        src.spin_once(0.05)
    stop = threading.Event()
    out = tmp_path / "r.mcap"
    with caplog.at_level(logging.WARNING, logger="recorder"):
        th = threading.Thread(target=recorder.main, args=({"output": str(out), "topics": ["Car1/lidar", "/nobody"]},
                                                          {}, "rec", stop.is_set), daemon=True)
        th.start()
        try:
            end = time.monotonic() + 20
            seq = 0
            while time.monotonic() < end and seq < 5:
                src.spin_once(0.05)
                if pub.subscribers:
                    pub.publish(examples.lidar_scan(seq=seq, n_points=50))
                    seq += 1
            time.sleep(0.5)
        finally:
            stop.set()
            th.join(10)
            src.close()
    got = [m.topic for m in iter_bag(out)]
    assert seq == 5 and got and set(got) == {"/Car1/lidar"}
    warned = [r.getMessage() for r in caplog.records if "no publisher of" in r.getMessage()]
    assert len([w for w in warned if "/nobody" in w]) == 1        # once, not every second
