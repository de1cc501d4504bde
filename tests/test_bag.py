"""MCAP bags: round trip, standard-reader compatibility, Ctrl-C'd recorder leaves a complete bag, replay timing."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

import msgs
from msgs import examples
from runtime.bag import BagError, BagWriter, bag_info, read_bag
from runtime.graph import free_port
from nodes.replay import load_schedule
from tests.master_wait import wait_for_master

pytestmark = pytest.mark.timeout(120)  # every test here is bounded, even if a process hangs

ROOT = Path(__file__).resolve().parent.parent


def _write(path, frames=10, vehicles=("Car1", "Car2"), period_ns=100_000_000):
    with BagWriter(path) as w:
        for seq in range(frames):
            for v in vehicles:
                w.write_message(f"/{v}/lidar", examples.lidar_scan(v, seq=seq, n_points=50, stamp_ns=seq * period_ns))
    return path


def test_roundtrip_and_info(tmp_path):
    p = _write(tmp_path / "a.mcap", frames=10)
    rows = read_bag(p)
    assert len(rows) == 20 and {r.topic for r in rows} == {"/Car1/lidar", "/Car2/lidar"}
    assert [r.publish_time_ns for r in rows] == sorted(r.publish_time_ns for r in rows)
    m = msgs.decode(rows[-1].payload)
    assert m.header.seq == 9 and m.points.shape == (50, 3)
    info = bag_info(p)
    assert info["messages"] == 20 and abs(info["duration_s"] - 0.9) < 1e-9
    assert info["topics"]["/Car1/lidar"] == {"type": "somv2v/LidarScan", "encoding": "msgpack", "count": 10}


def test_standard_mcap_reader_sees_encoding_and_schema(tmp_path):
    p = _write(tmp_path / "a.mcap", frames=2)
    with open(p, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        (ch,) = [c for c in summary.channels.values() if c.topic == "/Car1/lidar"]
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "msgpack" and schema.encoding == "jsonschema"
        js = json.loads(schema.data)
        assert js["properties"]["_type"] == {"const": "LidarScan"} and "points" in js["required"]
        n = sum(1 for _ in reader.iter_messages())
    assert n == 4


def test_unreadable_bag_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="junk.mcap"):
        read_bag(junk)
    with pytest.raises(BagError, match="no such file"):
        bag_info(tmp_path / "nope.mcap")
    with pytest.raises(BagError, match="a folder, not a bag file"):   # it said "no such file" (review, 30th session)
        bag_info(tmp_path)
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "info", str(junk)], capture_output=True, text=True,
                       cwd=ROOT, timeout=30)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_replay_schedule_start_offset_and_rate(tmp_path):
    p = _write(tmp_path / "a.mcap", frames=10)
    sched, length = load_schedule(p)
    assert length == 1_000_000_000 and sched[0][0] == 0.0 and sched[-1][0] == pytest.approx(0.9)
    sched, _ = load_schedule(p, start_s=0.5)
    assert len(sched) == 10 and sched[0][2].header.seq == 5 and sched[0][0] == 0.0
    sched, _ = load_schedule(p, topics=["/Car2/lidar"])
    assert {t for _, t, _ in sched} == {"/Car2/lidar"}
    with pytest.raises(Exception, match="past the end"):
        load_schedule(p, start_s=5)


def _spawn(node, *args, env):
    return subprocess.Popen([sys.executable, "-m", "runtime.runner", node, *args], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.fixture
def env():
    return dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")


def _wait_master(env):
    wait_for_master(env["SOMV2V_MASTER_URI"])


def test_recorder_interrupted_by_ctrl_c_leaves_a_complete_playable_bag(tmp_path, env):
    out = tmp_path / "rec.mcap"
    m = _spawn("master", env=env)
    procs = [m]
    try:
        _wait_master(env)
        rec = _spawn("recorder", f"output:={out}", env=env)
        procs.append(rec)
        src = _spawn("synthetic_lidar", "vehicles:=[Car1,Car2]", "rate_hz:=20", "n_points:=200",
                     "wait_subscribers:=true", env=env)
        procs.append(src)
        end = time.monotonic() + 30
        time.sleep(2.0)  # ~40 frames per topic reach the recorder
        assert src.poll() is None and rec.poll() is None
        rec.send_signal(signal.SIGINT)
        rec.wait(5)
        assert rec.returncode == 0, rec.stdout.read()
        info = bag_info(out)  # needs the summary: written only by a finished file
        assert info["messages"] > 10 and set(info["topics"]) == {"/Car1/lidar", "/Car2/lidar"}
        rows = read_bag(out)
        seqs = [msgs.decode(r.payload).header.seq for r in rows if r.topic == "/Car1/lidar"]
        assert seqs == sorted(seqs) and len(seqs) == len(set(seqs))
        assert time.monotonic() < end
        # ... and it plays back: replay it into a subscriber
        from runtime.client import Subscriber
        with Subscriber(["/Car1/lidar", "/Car2/lidar"], "LidarScan", master_uri=env["SOMV2V_MASTER_URI"]) as sub:
            src.send_signal(signal.SIGTERM)
            src.wait(5)
            rp = _spawn("replay", f"bag:={out}", "rate:=4", "wait_subscribers:=true", env=env)
            procs.append(rp)
            got = []
            while True:
                r = sub.recv(0.3)
                if r:
                    got.append(r)
                elif rp.poll() is not None:
                    break
            assert len(got) == info["messages"]
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(5)


def test_replay_keeps_original_timing_with_rate_and_loop(tmp_path, env):
    p = _write(tmp_path / "a.mcap", frames=5, vehicles=("Car1",), period_ns=200_000_000)  # 5 Hz, 1 s long
    m = _spawn("master", env=env)
    procs = [m]
    try:
        _wait_master(env)
        from runtime.client import Subscriber
        with Subscriber(["/Car1/lidar"], "LidarScan", master_uri=env["SOMV2V_MASTER_URI"]) as sub:
            for rate, loop in ((1.0, False), (2.0, True)):
                rp = _spawn("replay", f"bag:={p}", f"rate:={rate}", f"loop:={str(loop).lower()}",
                            "wait_subscribers:=true", env=env)
                procs.append(rp)
                got = []
                n_want = 5 if not loop else 12
                end = time.monotonic() + 20
                while len(got) < n_want and time.monotonic() < end:
                    r = sub.recv(0.2)
                    if r:
                        got.append((r[1].header.stamp_ns, r[2]))
                if loop:
                    rp.send_signal(signal.SIGTERM)
                rp.wait(5)
                assert len(got) == n_want
                gaps = [(b[1] - a[1]) / 1e9 for a, b in zip(got, got[1:])]
                # recorded 0.2 s apart -> 0.2 / rate s apart on the wall clock (loose: a shared 2-core machine)
                expect = 0.2 / rate
                assert abs(sorted(gaps)[len(gaps) // 2] - expect) < 0.03, gaps
                stamps = [s for s, _ in got]
                assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # loop shifts stamps forward
    finally:
        for p_ in procs:
            if p_.poll() is None:
                p_.send_signal(signal.SIGTERM)
                p_.wait(5)
