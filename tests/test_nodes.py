"""Nodes as pure functions, the CLI dispatcher, and a raw pyzmq + msgpack subscriber in another process."""
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import msgs
from msgs import examples
from runtime import cli, master, transport
from runtime.graph import free_port
from runtime.params import ParamError, parse_assignments, to_assignments
from nodes.scar import FrameAssembler, FramePipeline, fake_scans, select_links
from tests.master_wait import wait_for_master

pytestmark = pytest.mark.timeout(120)  # every test here is bounded, even if a process hangs

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "runtime.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=60, env=env)


# ------------------------------------------------------------------ CLI
def test_missing_command_module_says_what_it_needs(monkeypatch, capsys):
    monkeypatch.setattr(cli, "COMMANDS", cli.COMMANDS + [("frob", "somv2v.nope.cli:register", "x", "the frob extra")])
    assert cli.main(["frob", "now"]) == 2
    err = capsys.readouterr().err
    assert "this command needs the frob extra" in err and "somv2v.nope" in err


def test_som_error_becomes_one_line_and_exit_2(monkeypatch, capsys):
    from somv2v.errors import SomError

    def register(sub, name):
        def boom(args):
            raise SomError("the widget file x.yaml has no widgets")
        sub.add_parser(name).set_defaults(func=boom)
    import types
    mod = types.ModuleType("fake_cmds")
    mod.register = register
    monkeypatch.setitem(sys.modules, "fake_cmds", mod)
    monkeypatch.setattr(cli, "COMMANDS", [("boom", "fake_cmds:register", "", "")])
    assert cli.main(["boom"]) == 2
    assert capsys.readouterr().err.strip() == "somv2v boom: the widget file x.yaml has no widgets"


def test_one_argument_register_may_add_several_commands(monkeypatch):
    import types
    mod = types.ModuleType("fake_multi")
    calls = []

    def register(sub):
        for n in ("train", "evaluate"):
            sub.add_parser(n).set_defaults(func=lambda a, n=n: calls.append(n) or 0)
    mod.register = register
    monkeypatch.setitem(sys.modules, "fake_multi", mod)
    monkeypatch.setattr(cli, "COMMANDS", [("train", "fake_multi:register", "", ""),
                                          ("evaluate", "fake_multi:register", "", "")])
    assert cli.main(["evaluate"]) == 0 and calls == ["evaluate"]


def test_topic_tools_import_neither_torch_nor_sionna_and_fail_clearly_without_master():
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    code = ("import sys\nfrom runtime.cli import main\nrc = main(['topic', 'list'])\n"
            "print('LOADED', [m for m in ('torch', 'sionna', 'mitsuba') if m in sys.modules], rc)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert "LOADED [] 2" in r.stdout, r.stdout + r.stderr
    assert "no master answers" in r.stderr and "Traceback" not in r.stderr


def test_help_lists_every_command_group():
    r = _cli("--help")
    for name in ("launch", "topic", "bag", "bench", "run", "dataset", "train", "evaluate", "export", "channel"):
        assert name in r.stdout


def test_assignments_roundtrip_and_errors():
    params, remaps, name = parse_assignments(["rate_hz:=5", "links:=[Car1-Car2]", "model:=null", "/a:=/b",
                                              "__name:=x"])
    assert params == {"rate_hz": 5, "links": ["Car1-Car2"], "model": None} and remaps == {"/a": "/b"}
    assert parse_assignments(to_assignments(params, remaps, "x")) == (params, remaps, "x")
    with pytest.raises(ParamError, match="key:=value"):
        parse_assignments(["rate_hz=5"])
    with pytest.raises(ParamError, match="target"):
        parse_assignments(["/a:=b"])


def test_unknown_node_parameter_is_a_clear_error():
    r = subprocess.run([sys.executable, "-m", "runtime.runner", "synthetic_lidar", "colour:=red"], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2 and "unknown parameter(s) ['colour']" in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------------------ scar
def test_frame_assembler_waits_for_all_vehicles_or_the_timeout():
    asm = FrameAssembler(["Car1", "Car2", "Car3"], timeout_s=0.05)
    for v in ("Car1", "Car2"):
        asm.add(examples.lidar_scan(v, seq=1), now=0.0)
    assert asm.ready(0.01) is None
    asm.add(examples.lidar_scan("Car3", seq=1), now=0.02)
    stamp, scans = asm.ready(0.02)
    assert stamp == 100_000_000 and set(scans) == {"Car1", "Car2", "Car3"}
    asm.add(examples.lidar_scan("Car1", seq=1), now=0.03)  # late duplicate of a done frame: ignored
    assert asm.late == 0   # (the guard refused it as a repeated stamp before the assembler saw it)
    asm.add(examples.lidar_scan("Car1", seq=2), now=0.03)
    asm.add(examples.lidar_scan("Car2", seq=2), now=0.03)
    assert asm.ready(0.04) is None
    stamp, scans = asm.ready(0.09)  # timed out with two vehicles: a link
    assert stamp == 200_000_000 and set(scans) == {"Car1", "Car2"}
    asm.add(examples.lidar_scan("Car3", seq=3), now=0.5)
    assert asm.ready(0.6) is None and asm.unlinked == 1  # timed out alone: no link, dropped on its own
    # a newer complete frame wins over an older incomplete one, which is discarded
    asm.add(examples.lidar_scan("Car1", seq=3), now=1.0)
    for v in ("Car1", "Car2", "Car3"):
        asm.add(examples.lidar_scan(v, seq=4), now=1.0)
    assert asm.ready(1.0)[0] == 400_000_000 and asm.frames == {}


class CountingModel:
    def __init__(self):
        self.batches = []

    def predict(self, maps, boxes):
        assert boxes.shape == (maps.shape[0], 4)  # count models need each link's box
        self.batches.append(maps.shape[0])
        return maps[:, 0, ::8, ::8] * 1e-3 + np.arange(maps.shape[0], dtype=np.float32)[:, None, None] * 0


@pytest.fixture(scope="module")
def scenario_links():
    from somv2v.world.scenario import load_scenario
    return select_links(load_scenario(), "all")


def test_scar_pipeline_one_batch_per_frame_and_reverse_reuse_is_exact(scenario_links):
    vehicles = sorted({v for _, a, b in scenario_links for v in (a, b)})
    scans = fake_scans(vehicles, seed=3)
    m1, m2 = CountingModel(), CountingModel()
    reuse = FramePipeline(scenario_links, m1, reuse_reverse=True).run(scans, 7)
    full = FramePipeline(scenario_links, m2, reuse_reverse=False).run(scans, 7)
    assert m1.batches == [9] and m2.batches == [18]  # one inference per frame; 9 unordered pairs
    assert [m.link for m in reuse] == [l[0] for l in scenario_links]
    for a, b in zip(reuse, full):
        np.testing.assert_array_equal(a.features, b.features)
        np.testing.assert_array_equal(a.box, b.box)
        np.testing.assert_array_equal(a.density, b.density)
        assert a.header.stamp_ns == 7 and [s.vehicle for s in a.sources] == [a.tx, a.rx]
        msgs.decode(msgs.encode(a))  # a valid wire message


def test_scar_pipeline_skips_links_with_a_missing_scan(scenario_links):
    scans = fake_scans(["Car1", "Car2"])
    out = FramePipeline(scenario_links, CountingModel()).run(scans, 1)
    assert sorted(m.link for m in out) == ["Car1-Car2", "Car2-Car1"]
    with pytest.raises(Exception, match="not in"):
        from somv2v.world.scenario import load_scenario
        select_links(load_scenario(), ["Car1-Car9"])


# ------------------------------------------------------------------ channel
def test_channel_bank_gives_valid_states_and_restarts_a_link_when_time_goes_back():
    from nodes.channel import ChannelBank
    from somv2v.channel.api import ChannelParams
    bank = ChannelBank(ChannelParams.load("high"))
    states = []
    for seq in (0, 1, 2, 0):  # the last one: the source looped
        m = examples.scatterer_map("Car1-Car2", seq=seq)
        m.tx_pose[:], m.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
        state, scat = bank.update(m)
        states.append(msgs.decode(msgs.encode(state)))
        msgs.decode(msgs.encode(scat))
        assert scat.scatterers.shape[0] == scat.scatterer_class.shape[0] == scat.scatterer_cluster.shape[0]
    s = states[1]
    assert s.delay_s.shape == s.gain.shape == s.kind.shape and msgs.PATH_LOS in s.kind
    assert s.summary["distance_m"] == pytest.approx(40.0)
    assert "channel.model" in s.timings_ms and s.sources[0].vehicle == "Car1"


# ------------------------------------------------------------------ raw subscriber in another process
def test_raw_pyzmq_msgpack_subscriber_in_another_process_decodes_channel_state(monkeypatch):
    uri = f"tcp://127.0.0.1:{free_port()}"
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    stop = threading.Event()
    th = threading.Thread(target=master.serve, kwargs={"uri": uri, "should_stop": stop.is_set}, daemon=True)
    th.start()
    proc = None
    try:
        with transport.Node("pub") as node:
            pub = node.advertise("/links/Car1-Car2/channel", "ChannelState")
            for _ in range(10):
                node.spin_once(0.02)
            proc = subprocess.Popen([sys.executable, str(ROOT / "runtime" / "raw_subscriber_example.py"),
                                     "/links/Car1-Car2/channel", "3"], stdout=subprocess.PIPE, text=True,
                                    env=dict(os.environ, SOMV2V_MASTER_URI=uri))
            assert proc.stdout.readline().strip() == "ready"
            end = time.monotonic() + 10
            while pub.subscribers == 0:
                assert time.monotonic() < end
                node.spin_once(0.02)
            sent = []
            for seq in range(3):
                st = examples.channel_state("Car1-Car2", seq=seq, n_paths=5)
                sent.append(st)
                pub.publish(st)
                node.spin_once(0.02)
            lines = [json.loads(proc.stdout.readline()) for _ in range(3)]
            proc.wait(10)
        for line, st in zip(lines, sent):
            assert line["link"] == "Car1-Car2" and line["paths"] == 5 and line["summary"] == st.summary
            assert line["power"] == pytest.approx(float(np.sum(np.abs(st.gain) ** 2)), rel=1e-6)
            assert line["kinds"] == st.kind.tolist() and line["latency_ms"] >= 0
    finally:
        if proc and proc.poll() is None:
            proc.kill()
        stop.set()
        th.join(5)


# ------------------------------------------------------------------ topic tools against a live publisher
def test_topic_list_echo_hz_on_a_live_topic():
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    procs = [subprocess.Popen([sys.executable, "-m", "runtime.runner", "master"], env=env, cwd=ROOT)]
    try:
        wait_for_master(env["SOMV2V_MASTER_URI"], proc=procs[0])
        procs.append(subprocess.Popen([sys.executable, "-m", "runtime.runner", "synthetic_lidar",
                                       "vehicles:=[Car1]", "rate_hz:=10", "n_points:=50"], env=env, cwd=ROOT))
        hz = subprocess.Popen([sys.executable, "-m", "runtime.cli", "topic", "hz", "/Car1/lidar", "--window", "1",
                               "--duration", "4.5"], env=env, cwd=ROOT, stdout=subprocess.PIPE, text=True)
        echo = _cli("topic", "echo", "/Car1/lidar", "-n", "1", "--timeout", "20", env=env)
        assert echo.returncode == 0, echo.stderr
        assert "--- /Car1/lidar (LidarScan)" in echo.stdout and "points: <f4[50, 3]" in echo.stdout
        out, _ = hz.communicate(timeout=30)
        rates = [float(l.split(":")[1].split("Hz")[0]) for l in out.splitlines() if l.startswith("/Car1/lidar")]
        assert rates and 8.0 <= max(rates) <= 12.0, out
        lst = _cli("topic", "list", env=env)
        assert lst.returncode == 0
        (row,) = [l for l in lst.stdout.splitlines() if l.startswith("/Car1/lidar")]
        assert "LidarScan" in row
    finally:
        for p in procs[::-1]:
            p.terminate()
            p.wait(5)


def test_lidar_sim_node_publishes_each_vehicle_of_a_snapshot():
    from runtime.client import Subscriber
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    procs = [subprocess.Popen([sys.executable, "-m", "runtime.runner", "master"], env=env, cwd=ROOT)]
    try:
        with Subscriber(["/Car1/lidar", "/Car2/lidar"], "LidarScan", master_uri=env["SOMV2V_MASTER_URI"]) as sub:
            procs.append(subprocess.Popen([sys.executable, "-m", "runtime.runner", "lidar_sim", "vehicles:=[Car1,Car2]",
                                           "frames:=2", "rate_hz:=0", "loop:=false", "wait_subscribers:=true"],
                                          env=env, cwd=ROOT))
            got = []
            end = time.monotonic() + 60
            while len(got) < 4 and time.monotonic() < end:
                r = sub.recv(0.2)
                if r:
                    got.append(r[1])
        assert sorted((m.vehicle, m.snapshot) for m in got) == [("Car1", 1), ("Car1", 2), ("Car2", 1), ("Car2", 2)]
        for m in got:
            assert m.points.shape[1] == 3 and m.points.shape[0] > 1000 and m.header.frame_id == m.vehicle
            assert m.header.stamp_ns == (m.snapshot - 1) * 100_000_000
        procs[1].wait(10)
        assert procs[1].returncode == 0
    finally:
        for p in procs[::-1]:
            if p.poll() is None:
                p.terminate()
                p.wait(5)


def test_profile_env_writes_the_nodes_cprofile_on_a_clean_stop(tmp_path):
    """SOMV2V_PROFILE=DIR: the node's main thread under cProfile, DIR/<name>.prof written when it stops."""
    import pstats
    import signal
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}", SOMV2V_PROFILE=str(tmp_path / "prof"))
    p = subprocess.Popen([sys.executable, "-m", "runtime.runner", "master"], env=env, cwd=ROOT)
    try:
        wait_for_master(env["SOMV2V_MASTER_URI"], proc=p)
    finally:
        p.send_signal(signal.SIGINT)
        assert p.wait(10) == 0
    stats = pstats.Stats(str(tmp_path / "prof" / "master.prof"))
    assert any(f.endswith("master.py") for f, _, _ in stats.stats), "the node's own code is not in the profile"


def test_the_raw_publisher_example_feeds_a_somv2v_subscriber(bus):
    """A client probe (22nd session): how to register a publisher with the master was written nowhere (its op
    was found by guessing). runtime/raw_publisher_example.py (pyzmq + msgpack only, docs/streaming.md) runs in
    a process of its own; the project's Subscriber finds it through the master and decodes every scan."""
    from runtime.client import Subscriber
    from runtime.introspect import topics_table
    from runtime import master as master_mod
    proc = subprocess.Popen([sys.executable, str(ROOT / "runtime" / "raw_publisher_example.py"), "Car7", "5", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, SOMV2V_MASTER_URI=bus))
    try:
        assert proc.stdout.readline().startswith("ready")
        end = time.monotonic() + 10
        table = {}
        while "/Car7/lidar" not in table:
            assert time.monotonic() < end, "the raw publisher never reached the master's list"
            table = topics_table(master_mod.request({"op": "list"}, bus)["nodes"])
            time.sleep(0.05)
        assert table["/Car7/lidar"]["type"] == "LidarScan"
        got = []
        with Subscriber(["/Car7/lidar"]) as sub:
            while len(got) < 5 and time.monotonic() < end + 10:
                r = sub.recv(0.2)
                if r is not None:
                    got.append(r[1])
        assert [m.header.seq for m in got] == [0, 1, 2, 3, 4]
        assert all(m.vehicle == "Car7" and m.points.shape == (2000, 3) and m.points.dtype == np.float32 for m in got)
        assert proc.wait(10) == 0 and "refused" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
