"""CURVE on loopback: `somv2v keys generate`, an allowed node gets data, a keyless one is refused."""
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from msgs import examples
from runtime import curve, master, transport
from runtime.graph import free_port
from tests.master_wait import wait_for_master

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(120)


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "runtime.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          env=env or dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)


def test_keys_generate_writes_pairs_and_a_master(tmp_path):
    r = _cli("keys", "generate", str(tmp_path / "k"), "alice", "bob")
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (tmp_path / "k").iterdir())
    assert names == ["alice.key", "alice.key_secret", "bob.key", "bob.key_secret", "master.key", "master.key_secret"]
    assert oct((tmp_path / "k" / "alice.key_secret").stat().st_mode & 0o777) == "0o600"
    r = _cli("keys", "generate", str(tmp_path / "k"), "alice")  # never overwrite a secret
    assert r.returncode == 2 and "exists" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_a_missing_key_is_one_line_exit_2(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), SOMV2V_CURVE_KEYS=str(tmp_path / "none"),
               SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    r = _cli("topic", "list", env=env)
    assert r.returncode == 2 and "SOMV2V_CURVE_KEYS" in r.stderr and "Traceback" not in r.stderr
    curve.generate(tmp_path / "k", ["a"])
    env.update(SOMV2V_CURVE_KEYS=str(tmp_path / "k"), SOMV2V_CURVE_NAME="zed")
    r = _cli("topic", "list", env=env)
    assert r.returncode == 2 and "zed.key_secret" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_curve_bus_delivers_to_allowed_nodes_and_refuses_a_keyless_one(tmp_path, monkeypatch):
    curve.generate(tmp_path, ["node"])
    uri = f"tcp://127.0.0.1:{free_port()}"
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    monkeypatch.setenv("SOMV2V_CURVE_KEYS", str(tmp_path))
    stop = threading.Event()
    th = threading.Thread(target=master.serve, kwargs={"uri": uri, "should_stop": stop.is_set}, daemon=True)
    th.start()
    got = []
    try:
        wait_for_master(uri, 5)
        with transport.Node("pub") as pn, transport.Node("sub") as sub:
            pub = pn.advertise("/links/A-B/channel", "ChannelState")
            sub.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m.header.seq))
            monkeypatch.delenv("SOMV2V_CURVE_KEYS")
            with transport.Node("keyless") as intruder:
                assert intruder.keys is None
                intruder.subscribe("/links/A-B/channel", "ChannelState")
                import zmq
                raw = intruder.ctx.socket(zmq.SUB)
                raw.setsockopt(zmq.SUBSCRIBE, b"")
                raw.connect(pn.endpoint)
                end = time.monotonic() + 10
                while pub.subscribers == 0 and time.monotonic() < end:
                    for n in (pn, sub, intruder):
                        n.spin_once(0.01)
                stolen = 0
                for i in range(30):
                    pub.publish(examples.channel_state(seq=i))
                    for n in (pn, sub):
                        n.spin_once(0.01)
                    stolen += len(intruder.poll(0.01))
                    while raw.poll(0):
                        raw.recv_multipart()
                        stolen += 1
                raw.close(0)
                assert pub.subscribers == 1  # the keyless SUBs never completed a handshake
                assert stolen == 0 and not intruder.master_seen
            assert len(got) >= 25 and got == sorted(got)
    finally:
        stop.set()
        th.join(5)


def test_a_tool_refused_by_a_curve_master_is_told_about_the_keys(tmp_path, monkeypatch, capsys):
    # a client probe, 23rd session: without keys, or with a key the master does not allow, `node list` said only
    # "no master answers ... (start one with `somv2v launch FILE` ...)" with a CURVE master up
    from runtime.cli import main as cli_main
    from tests.test_bad_input_cli import one_line_error
    curve.generate(tmp_path / "ok", ["node"])
    curve.generate(tmp_path / "other", ["node"])   # another master's key and pair
    uri = f"tcp://127.0.0.1:{free_port()}"
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    monkeypatch.setenv("SOMV2V_CURVE_KEYS", str(tmp_path / "ok"))
    stop = threading.Event()
    th = threading.Thread(target=master.serve, kwargs={"uri": uri, "should_stop": stop.is_set}, daemon=True)
    th.start()
    try:
        wait_for_master(uri, 5)
        assert cli_main(["node", "list"]) == 0
        capsys.readouterr()
        monkeypatch.delenv("SOMV2V_CURVE_KEYS")
        one_line_error(capsys, ["node", "list"], "no master answers", "if the master requires CURVE, set "
                       "SOMV2V_CURVE_KEYS")
        monkeypatch.setenv("SOMV2V_CURVE_KEYS", str(tmp_path / "other"))
        one_line_error(capsys, ["topic", "list"], "no master answers", "if the master requires CURVE, check that "
                       f"SOMV2V_CURVE_KEYS={tmp_path / 'other'}")
    finally:
        stop.set()
        th.join(5)
