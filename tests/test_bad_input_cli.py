"""Bad files and parameters stop a command with one line; hostile states are kept out of the monitor's table;
a user's bag is never replaced (review: a hostile-input probe of the CLI and the live graph, eighteenth session).
Each case below was a traceback, a silent acceptance or an overwrite before."""
import json
import math

import numpy as np
import pytest

from msgs import examples
from runtime.cli import main as cli_main


def one_line_error(capsys, argv, *needles):
    rc = cli_main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


@pytest.fixture
def binary(tmp_path):
    p = tmp_path / "binary.yaml"
    p.write_bytes(b"\xff\xfe\x00bad")
    return p


def test_files_that_are_not_text_stop_with_one_line(capsys, binary):
    one_line_error(capsys, ["launch", "--check", str(binary)], str(binary), "cannot read it as text")
    one_line_error(capsys, ["scenario", "validate", str(binary)], str(binary), "cannot read it as text")


def test_a_scenario_that_is_not_yaml_or_asks_for_too_many_snapshots_stops_with_one_line(capsys, tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("name: x\nsnapshots: [1, 2\n")
    one_line_error(capsys, ["scenario", "validate", str(p)], "not valid YAML (line")
    from somv2v.world.scenario import DEFAULT_SCENARIO
    text = DEFAULT_SCENARIO.read_text()
    import re
    big = tmp_path / "big.yaml"
    big.write_text(re.sub(r"(?m)^snapshots:.*$", "snapshots: 1000000000000", text, count=1))
    one_line_error(capsys, ["scenario", "validate", str(big)], "snapshots", "more than")


def test_paths_the_command_cannot_write_stop_with_one_line(capsys, tmp_path):
    d = tmp_path / "adir.mcap"
    d.mkdir()
    one_line_error(capsys, ["bag", "sim", str(d), "--seconds", "0.2"], str(d), "is a directory")   # checked before the work since the 23rd session
    one_line_error(capsys, ["bag", "sim", str(tmp_path / "x.mcap"), "--seconds", "-1"], "--seconds")


def test_a_checkpoint_that_is_not_one_stops_export_with_one_line(capsys, tmp_path):
    pytest.importorskip("torch")
    junk = tmp_path / "junk.pt"
    junk.write_text("junk\n")
    one_line_error(capsys, ["export", str(junk), "--out", str(tmp_path / "x.onnx")], str(junk), "checkpoint")


def test_export_refuses_to_replace_the_bag_it_reads(capsys, tmp_path):
    from runtime.bag import BagWriter
    bag = tmp_path / "b.mcap"
    with BagWriter(bag) as w:
        pass
    before = bag.read_bytes()
    one_line_error(capsys, ["bag", "export", str(bag), "--foxglove", str(bag)], "must not be the input")
    assert bag.read_bytes() == before


def test_bench_never_simulates_over_a_users_bag(capsys, tmp_path):
    from runtime.bench import ensure_bag
    from somv2v.errors import SomError
    bad = tmp_path / "killed.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)   # an unfinished recording: recover it, do not replace it
    before = bad.read_bytes()
    with pytest.raises(SomError, match="bag recover"):
        ensure_bag(bad, 1.0)
    assert bad.read_bytes() == before
    one_line_error(capsys, ["bench", "--bag", str(bad), "--links", "1", "--seconds", "1", "--no-floors"],
                   "cannot read it as a bag")
    assert bad.read_bytes() == before
    one_line_error(capsys, ["bench", "--seconds", "-1"], "--seconds")


def test_node_parameters_out_of_range_or_nan_are_refused():
    from runtime.params import ParamError, get
    for v in (math.nan, math.inf, -1.0, 0.0):
        with pytest.raises(ParamError, match="max_ahead_s"):
            get({"max_ahead_s": v}, "max_ahead_s", 1.0, float, "scar", above=0, hi=3600)
    with pytest.raises(ParamError, match="NaN"):
        get({"x": math.nan}, "x", 1.0, float, "n")      # NaN is never a value, bounds or not
    with pytest.raises(ParamError, match=">= 1"):
        get({"feature_threads": 0}, "feature_threads", 2, int, "scar", lo=1)
    assert get({"x": 3}, "x", 1.0, float, "n", above=0) == 3.0 and get({}, "x", 2, int, "n", lo=1) == 2


@pytest.mark.parametrize("node, assignment, needle", [
    ("scar", "max_ahead_s:=.nan", "NaN"), ("scar", "max_ahead_s:=.inf", "max_ahead_s"),
    ("channel", "max_ahead_s:=-1", "max_ahead_s"), ("lidar_sim", "rate_hz:=-5", "rate_hz"),
    ("channel", "track_speed_mps:=0", "track_speed_mps"), ("scar", "sync_tolerance_ms:=-1", "sync_tolerance_ms"),
    ("scar", "feature_threads:=0", "feature_threads"), ("scar", "frame_timeout_ms:=-1", "frame_timeout_ms"),
])
def test_somv2v_run_refuses_bad_parameters_in_one_line(node, assignment, needle):
    # in a process of its own: a node that started its kernels' background loads before reading its parameters
    # left such a thread in the test process, and it deadlocked a later test's fork (the relabel pool)
    run_one_line_error(["run", node, assignment], needle)


@pytest.mark.parametrize("node, params", [("scar", {"feature_threads": 0}), ("scar", {"model": 3}),
                                          ("channel", {"gather_ms": 500}), ("channel", {"seed": "x"})])
def test_a_refused_parameter_leaves_no_background_thread(node, params):
    import subprocess
    import sys
    child = (f"import threading, nodes.{node} as n\nfrom runtime.params import ParamError\n"
             f"try:\n    n.main({params!r}, {{}}, 'x', lambda: True)\nexcept ParamError as e:\n    print('refused', e)\n"
             "print(sorted(t.name for t in threading.enumerate()))")
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("refused"), r.stdout + r.stderr
    assert r.stdout.splitlines()[-1] == "['MainThread']", r.stdout


def run_one_line_error(argv, *needles):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "runtime.cli", *argv], capture_output=True, text=True, timeout=120)
    err = r.stderr.strip()
    assert r.returncode == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize("block, needle", [
    ({"chi_s": "x"}, "chi_s"), ({"chi_s": 10**400}, "out of range"), ({"dist_table_m": [math.nan] * 9}, "finite"),
    ({"k_factor_db_table": [math.nan] * 9}, "finite"), ({"chi_s": -5.0}, "chi_s"), ({"theta_table": 5}, "list"),
])
def test_a_bad_channel_parameter_file_stops_with_one_line_naming_the_field(tmp_path, block, needle):
    from somv2v.channel.errors import ChannelParamsError
    from somv2v.channel.params import PARAMS_PATH, ChannelParams
    doc = json.loads(PARAMS_PATH.read_text())
    doc["vtd"]["high"].update(block)
    p = tmp_path / "p.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(ChannelParamsError, match=needle) as e:
        ChannelParams.load("high", p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    for text in ("[1, 2]", '{"vtd": [1]}', '{"vtd": {"high": "x"}}'):
        p.write_text(text)
        with pytest.raises(ChannelParamsError, match=str(p)):
            ChannelParams.load("high", p)
    p.write_bytes(b"\xff\xfe")
    with pytest.raises(ChannelParamsError, match="cannot read"):
        ChannelParams.load("high", p)


def test_the_monitor_shows_only_finite_states_of_its_own_link():
    from nodes.monitor import shown
    good = examples.channel_state("Car1-Car2")
    assert shown("Car1-Car2", good)
    assert not shown("Car2-Car1", good)          # another link's state on this topic
    bad = examples.channel_state("Car1-Car2")
    bad.summary["rms_delay_spread_s"] = math.nan
    assert not shown("Car1-Car2", bad)
    bad = examples.channel_state("Car1-Car2")
    bad.gain = np.full_like(bad.gain, np.nan)
    assert not shown("Car1-Car2", bad)


def test_the_channel_node_rejects_a_map_with_a_negative_point_count():
    from nodes.channel import ChannelBank, MapGate
    from somv2v.channel.api import ChannelParams
    counters = {}
    gate = MapGate(ChannelBank(ChannelParams.load("high")), counters)
    m = examples.scatterer_map("Car1-Car2", seq=1)
    m.tx_pose[:], m.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
    m.n_valid = -5
    assert gate.process("/links/Car1-Car2/density", m) == [] and counters["rejected"] == 1


def test_a_closed_pipe_still_ends_a_command_quietly(monkeypatch):
    """`somv2v topic list | head`: BrokenPipeError is an OSError; the one-line OSError clause must not take it."""
    import io
    import sys

    import runtime.cli_topic as ct

    class Err(io.StringIO):
        def close(self):   # the CLI closes stderr on a broken pipe: keep what was written readable
            self.closed_by_cli = True
    err = Err()
    monkeypatch.setattr(sys, "stderr", err)

    def closed(args):
        raise BrokenPipeError(32, "Broken pipe")
    monkeypatch.setattr(ct, "_list", closed)
    assert cli_main(["topic", "list"]) == 0
    assert err.getvalue() == "" and err.closed_by_cli


def test_a_node_stopped_by_an_os_error_exits_1_so_the_launcher_respawns_it(capsys, monkeypatch):
    """The launcher stops the whole launch on exit 2 (a configuration error) and respawns on 1: a full disk or a
    file being replaced must not take every node down."""
    import runtime.runner as rr

    def full(*a, **k):
        raise OSError(28, "No space left on device", "/data/rec.mcap")
    monkeypatch.setattr(rr, "run", full)
    assert rr.main(["recorder"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "recorder: /data/rec.mcap: No space left on device"


def test_client_misuse_raises_a_clear_error_not_a_zmq_one():
    """Review (second probe, eighteenth session): a str of topics subscribed to its characters, an unknown
    type was accepted and every message counted malformed, a bad master URI, a NaN timeout and use after
    close ended deep in zmq."""
    from runtime.client import Subscriber
    from runtime.config import ConfigError
    with pytest.raises(TypeError, match="list of topic names"):
        Subscriber("/Car1/lidar")
    with pytest.raises(ValueError, match="msg_type 'NoSuchType'"):
        Subscriber(["/Car1/lidar"], msg_type="NoSuchType")
    for uri in ("garbage", "http://127.0.0.1:11511"):
        with pytest.raises(ConfigError, match="expected tcp://HOST:PORT"):
            Subscriber(["/Car1/lidar"], master_uri=uri)
    sub = Subscriber(["/Car1/lidar"], "LidarScan", master_uri="tcp://127.0.0.1:1")   # nobody there
    with pytest.raises(ValueError, match="NaN"):
        sub.recv(float("nan"))
    assert sub.recv(0.05) is None
    sub.close()
    sub.close()   # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        sub.recv(0.05)


def test_replay_channel_fit_and_foxglove_refuse_values_that_crashed_or_misled(capsys, tmp_path):
    from runtime.bag import BagWriter
    bag = tmp_path / "b.mcap"
    with BagWriter(bag) as w:
        w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=1, n_points=10))
    one_line_error(capsys, ["bag", "play", str(bag), "--start", "inf"], "start")
    one_line_error(capsys, ["bag", "play", str(bag), "-r", "inf"], "rate")
    out = tmp_path / "params.json"
    one_line_error(capsys, ["channel", "fit", "--data", str(tmp_path), "--max-snapshots", "0", "--out", str(out)],
                   "--max-snapshots")
    assert not out.exists()
    run_one_line_error(["run", "foxglove", "port:=99999"], "port")


def test_refused_arguments_write_nothing(tmp_path):
    # review, eighteenth session: each of these was accepted, or refused only after creating a folder
    run_one_line_error(["keys", "generate", str(tmp_path / "k"), "../evil"], "plain word")
    assert not (tmp_path / "k").exists()
    run_one_line_error(["scenario", "generate", "--count", "2", "--out", str(tmp_path / "s6.yaml")], "give a folder")
    assert not (tmp_path / "s6.yaml").exists()
    run_one_line_error(["bag", "export", str(tmp_path / "in.mcap"), "--foxglove", str(tmp_path / "o.mcap"),
                        "--max-points", "-1"], "--max-points -1")
    assert list(tmp_path.iterdir()) == []


def test_a_missing_optional_package_names_its_own_extra(monkeypatch):
    """A README probe (22nd session): `bag export --foxglove` without foxglove-sdk said `pip install -e '.[io]'`,
    which does not install it (it is in `view`, and its pip name is foxglove-sdk)."""
    import builtins

    from somv2v.io.errors import LogFormatError, need
    real = builtins.__import__

    def fake(name, *a, **k):
        if name.split(".")[0] in ("foxglove", "rosbags"):
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", fake)
    import importlib
    monkeypatch.setattr(importlib, "import_module", lambda n: fake(n))
    with pytest.raises(LogFormatError, match=r"'foxglove-sdk', of the `view` extra .*\.\[view\]"):
        need("foxglove", "bag export --foxglove")
    with pytest.raises(LogFormatError, match=r"'rosbags', of the `io` extra"):
        need("rosbags.highlevel", "ROS bag import")
