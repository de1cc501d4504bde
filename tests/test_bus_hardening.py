"""Issue 15, the bus hardened: each review finding reproduced (these tests fail on the code before the fix)."""
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest
import zmq

import msgs
from msgs import examples
from runtime import master, transport
from runtime.graph import free_port
from tests.master_wait import wait_for_master

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(120)


def env():
    return dict(os.environ, PYTHONPATH=str(ROOT))


class Master:
    """A master in a thread that can be stopped and started again on the same URI."""

    def __init__(self, uri):
        self.uri, self.thread, self.stop = uri, None, None

    def start(self):
        self.stop = threading.Event()
        self.thread = threading.Thread(target=master.serve, kwargs={"uri": self.uri, "should_stop": self.stop.is_set},
                                       daemon=True)
        self.thread.start()
        wait_for_master(self.uri, 5)

    def halt(self):
        self.stop.set()
        self.thread.join(5)


@pytest.fixture
def bus(monkeypatch):
    uri = f"tcp://127.0.0.1:{free_port()}"
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    m = Master(uri)
    m.start()
    yield m
    m.halt()


def spin_until(nodes, cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for n in nodes:
            n.spin_once(0.01)
        if cond():
            return True
    return False


def seqs_of(got):
    return [m.header.seq for m in got]


def gaps(seqs):
    return sum(b - a - 1 for a, b in zip(seqs, seqs[1:]) if b > a)


# ---------------------------------------------------------------- 1. libzmq abort on disconnect
FLOOD_SUBSCRIBER = r"""
import sys, time
from runtime import transport
n = transport.Node("sub")
n.subscribe("/links/A-B/channel", "ChannelState")
end, got = time.monotonic() + float(sys.argv[1]), 0
while time.monotonic() < end:
    got += len(n.poll(0.01))
print(got, flush=True)
"""


def test_subscriber_survives_the_master_dropping_a_flooding_publisher(bus):
    """The review: `Assertion failed: !_more (src/fq.cpp:80)`, exit -6, when the master drops a publisher whose
    multipart messages are queued. Here the master forgets the publisher every 0.15 s while it floods."""
    sub = subprocess.Popen([sys.executable, "-c", FLOOD_SUBSCRIBER, "6"], env=env(), stdout=subprocess.PIPE, text=True)
    pn = transport.Node("pub")
    try:
        pn.advertise("/links/A-B/channel", "ChannelState")
        payload = msgs.encode(examples.channel_state("A-B"))
        end, last_bye, byes = time.monotonic() + 6.5, 0.0, 0
        while time.monotonic() < end and sub.poll() is None:
            pn.spin_once(0)
            for _ in range(50):
                pn._pub_sock.send_multipart([b"/links/A-B/channel", payload])
            if time.monotonic() - last_bye > 0.15:
                master.request({"op": "bye", "id": pn.id}, bus.uri)  # as an expiry or a restart would
                last_bye = time.monotonic()
                byes += 1
        out, _ = sub.communicate(timeout=20)
    finally:
        pn.close()
        if sub.poll() is None:
            sub.kill()
    assert sub.returncode == 0, f"subscriber died with {sub.returncode} after {byes} drops"
    assert int(out.strip()) > 0


# ---------------------------------------------------------------- 2. decode hardening in the node
def test_a_nested_message_is_counted_as_malformed_and_the_subscriber_goes_on(bus):
    w = msgpack.unpackb(msgs.encode(examples.channel_state(seq=1)), raw=False)
    nested = 0
    for _ in range(1000):
        nested = [nested]
    w["header"]["seq"] = nested  # the review's 1.7 KB killer
    bad = msgpack.packb(w, use_bin_type=True)
    assert len(bad) < 2000
    got = []
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        sub.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m.header.seq))
        pub = pn.advertise("/links/A-B/channel", "ChannelState")
        assert spin_until([pn, sub], lambda: pub.subscribers > 0)
        pub.publish_raw(bad)
        pub.publish(examples.channel_state(seq=2))
        assert spin_until([sub], lambda: got == [2])
        assert sub.subs["/links/A-B/channel"].malformed == 1


def test_any_decode_exception_is_malformed_not_a_crash(monkeypatch):
    node = transport.Node("sub", master_uri=f"tcp://127.0.0.1:{free_port()}")
    try:
        node.subscribe("/x", None)

        def boom(*a, **k):
            raise RecursionError("deep")
        monkeypatch.setattr(msgs, "decode", boom)
        assert node.decode("/x", b"\x80") is None
        assert node.subs["/x"].malformed == 1
    finally:
        node.close()


# ---------------------------------------------------------------- 3. same-name nodes
def test_two_live_nodes_with_the_same_name_do_not_evict_each_other(bus):
    """Two `bag play` used to register as `replay` and knock each other out of the master (30 of ~300 messages)."""
    got = {"/a/lidar": [], "/b/lidar": []}
    with transport.Node("replay") as p1, transport.Node("replay") as p2, transport.Node("sub") as sub:
        pubs = [p1.advertise("/a/lidar", "ChannelState"), p2.advertise("/b/lidar", "ChannelState")]
        for t in got:
            sub.subscribe(t, "ChannelState", lambda t, m, r: got[t].append(m.header.seq))
        assert spin_until([p1, p2, sub], lambda: all(p.subscribers > 0 for p in pubs), 10)
        for i in range(150):  # 3 s at 50 Hz: several heartbeats of each
            for p in pubs:
                p.publish(examples.channel_state(seq=i))
            spin_until([p1, p2, sub], lambda: False, 0.02)
        assert spin_until([p1, p2, sub], lambda: all(len(v) == 150 for v in got.values()), 5), \
            {t: len(v) for t, v in got.items()}
        names = [n["node"] for n in master.request({"op": "list"}, bus.uri)["nodes"]]
        assert names.count("replay") == 2


def test_registry_keeps_a_same_name_record_whose_pid_lives_or_is_on_another_host():
    reg = master.Registry()
    reg.handle({"op": "heartbeat", "id": "r-1", "node": "replay", "pid": os.getpid(), "host": reg.host}, 0)
    reg.handle({"op": "heartbeat", "id": "r-2", "node": "replay", "pid": os.getpid() + 1, "host": reg.host}, 0)
    reg.handle({"op": "heartbeat", "id": "s-1", "node": "scar", "pid": 1, "host": "elsewhere"}, 0)
    reg.handle({"op": "heartbeat", "id": "s-2", "node": "scar", "pid": 2, "host": "elsewhere"}, 0)
    assert set(reg.nodes) == {"r-1", "r-2", "s-1", "s-2"}


def test_cli_bag_commands_use_unique_node_names():
    from runtime.cli_bag import cli_node_name
    assert cli_node_name("replay") == f"replay_{os.getpid()}"
    p = subprocess.run([sys.executable, "-c", "from runtime.cli_bag import cli_node_name; print(cli_node_name('replay'))"],
                       env=env(), capture_output=True, text=True)
    assert p.stdout.strip() != cli_node_name("replay")


# ---------------------------------------------------------------- 4. drops counted
def test_slow_subscriber_drops_equal_the_seq_gaps(bus):
    """The review: a subscriber reading 2 ms per message got 2,000 of 6,000 and `dropped` stayed 0."""
    got = []

    done = threading.Event()

    def slow(t, m, r):   # 5 ms a message while flooding: slower than the flood even on a loaded machine
        got.append(m.header.seq)
        if not done.is_set():
            time.sleep(0.005)

    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/links/A-B/density", "ScattererMap")
        sub.subscribe("/links/A-B/density", "ScattererMap", slow)
        assert spin_until([pn, sub], lambda: pub.subscribers > 0)
        maps = [examples.scatterer_map("A-B", seq=i, grid=20) for i in range(10)]

        def flood():  # the publisher never blocks: what does not fit the high-water marks is lost
            for i in range(6000):
                m = maps[i % 10]
                m.header.seq = i
                pub.publish(m)
            done.set()
        th = threading.Thread(target=flood)
        th.start()
        while not done.is_set():
            sub.spin_once(0.05)
        th.join()
        # Drain what is queued (up to both high-water marks: thousands of messages) until the
        # subscriber has gone quiet, so the last message finds room; a fixed 1 s was too short on
        # a loaded machine, and the last one was lost at the full publisher queue.
        quiet_since, n = time.monotonic(), len(got)
        end = time.monotonic() + 60
        while time.monotonic() < end and time.monotonic() - quiet_since < 0.5:
            sub.spin_once(0.05)
            if len(got) != n:
                quiet_since, n = time.monotonic(), len(got)
        m = maps[0]
        m.header.seq = 6000  # one more, once there is room: a loss at the tail becomes a gap
        pub.publish(m)
        assert spin_until([sub], lambda: got and got[-1] == 6000, 10)
    st = sub.subs["/links/A-B/density"]
    assert got == sorted(got) and len(got) < 6001, "nothing was lost: the test did not overflow anything"
    assert st.dropped == gaps(got) > 0
    assert len(got) + st.dropped == 6001 - got[0]


def test_latest_topics_use_a_small_high_water_mark(bus):
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pn.advertise("/Car1/lidar", "LidarScan")
        sub.subscribe("/Car1/lidar", "LidarScan", latest=True)
        sub.subscribe("/links/A-B/channel", "ChannelState")
        assert pn._pub_sock.getsockopt(zmq.SNDHWM) == transport.LATEST_HWM
        assert sub._latest_sock.getsockopt(zmq.RCVHWM) == transport.LATEST_HWM
        assert sub._sub_sock.getsockopt(zmq.RCVHWM) == transport.RELIABLE_HWM


def test_latest_topic_drops_are_the_seq_gaps(bus):
    """Replaced frames and frames lost to a high-water mark both count: dropped = the seq gaps."""
    got = []
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/Car1/lidar", "LidarScan")
        sub.subscribe("/Car1/lidar", "LidarScan", lambda t, m, r: got.append(m.header.seq), latest=True)
        assert spin_until([pn, sub], lambda: pub.subscribers > 0)
        scan = examples.lidar_scan(n_points=2000)  # 24 kB: a burst of 3000 overflows every buffer on the way
        pub.publish(scan)
        assert spin_until([sub], lambda: got == [0])
        for i in range(1, 3001):
            scan.header.seq = i
            pub.publish(scan)
        spin_until([sub], lambda: False, 1.0)
        scan.header.seq = 3001  # once there is room again: a loss at the tail becomes a gap
        pub.publish(scan)
        assert spin_until([sub], lambda: got and got[-1] == 3001)
        st = sub.subs["/Car1/lidar"]
        assert st.dropped == 3002 - len(got) == gaps(got)


# ---------------------------------------------------------------- 5. data path without the master
def _stream(pub, seq0, n, period=0.01, spin=()):
    for i in range(n):
        pub.publish(examples.channel_state(seq=seq0 + i))
        spin_until(spin, lambda: False, period) if spin else time.sleep(period)
    return seq0 + n


def test_a_master_restart_loses_no_message(bus):
    got = []
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/links/A-B/channel", "ChannelState")
        sub.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m))
        assert spin_until([pn, sub], lambda: pub.subscribers > 0 and sub.subs["/links/A-B/channel"].endpoints)
        seq = _stream(pub, 0, 20, spin=[sub, pn])
        bus.halt()
        bus.start()  # a fresh master: the subscriber asks before the publisher has told it anything
        sub._next_heartbeat = 0
        first = sub.master_started_ns
        seq = _stream(pub, seq, 50, spin=[sub])  # the publisher does not heartbeat meanwhile
        assert sub.master_started_ns != first, "the subscriber never heard the new master"
        seq = _stream(pub, seq, 50, spin=[sub, pn])
        assert spin_until([sub], lambda: len(got) == seq)
    assert seqs_of(got) == list(range(seq)) and sub.subs["/links/A-B/channel"].dropped == 0


def test_a_publisher_with_stalled_heartbeats_is_not_cut_off(bus):
    got = []
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/links/A-B/channel", "ChannelState")
        sub.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m))
        assert spin_until([pn, sub], lambda: pub.subscribers > 0 and sub.subs["/links/A-B/channel"].endpoints)
        # the publisher keeps sending but sends no heartbeat for longer than the expiry (publish() heartbeats
        # when one is due since the 23rd session: held off here, as a node whose heartbeats stall); within
        # transport.GONE_S its subscribers stay
        pn._next_heartbeat = float("inf")
        seq = _stream(pub, 0, int((master.EXPIRY_S + 1.5) / 0.02), period=0.02, spin=[sub])
        assert not [n for n in master.request({"op": "list"}, bus.uri)["nodes"] if n["node"] == "pub"], "not expired"
        assert spin_until([sub], lambda: len(got) == seq)
    assert seqs_of(got) == list(range(seq))


# ---------------------------------------------------------------- 6. heartbeat validation
@pytest.mark.parametrize("bad, match", [
    ({"op": "heartbeat"}, "id"),
    ({"op": "heartbeat", "id": "x-1"}, "node"),
    ({"op": "heartbeat", "id": "x-1", "node": "x", "endpoint": 3}, "endpoint"),
    ({"op": "heartbeat", "id": "x-1", "node": "x", "endpoint": "http://a:1"}, "endpoint"),
    ({"op": "heartbeat", "id": "x-1", "node": "x", "endpoint": "tcp://a:1", "pubs": [1]}, "pubs"),
    ({"op": "heartbeat", "id": "x-1", "node": "x", "subs": {"/t": 5}}, "subs"),
    ({"op": "heartbeat", "id": "x-1", "node": "x", "pubs": {"/t": {}}}, "endpoint"),
])
def test_bad_heartbeats_are_refused_counted_and_not_registered(bus, bad, match):
    rep = master.request(bad, bus.uri)
    assert rep["ok"] is False and match in rep["error"]
    listing = master.request({"op": "list"}, bus.uri)
    assert listing["nodes"] == [] and listing["stats"]["rejected_heartbeats"] == 1


def test_a_node_counts_the_masters_refusals():
    node = transport.Node("x", master_uri=f"tcp://127.0.0.1:{free_port()}")
    try:
        node._apply_master_reply({"ok": False, "error": "bad heartbeat: id"})
        assert node.master_errors == 1 and not node.master_seen
    finally:
        node.close()


# ---------------------------------------------------------------- 7. prefix and catch-all subscriptions
def test_prefix_and_catch_all_subscribers_get_messages_nobody_else_asked_for(bus):
    got = []
    ctx = zmq.Context()
    raw = ctx.socket(zmq.SUB)
    raw.setsockopt(zmq.LINGER, 0)
    raw.setsockopt(zmq.SUBSCRIBE, b"")  # everything, straight from the publisher's endpoint
    try:
        with transport.Node("pub") as pn, transport.Node("sub") as sub:
            pub = pn.advertise("/links/A-B/channel", "ChannelState")
            other = pn.advertise("/Car1/lidar", "LidarScan")
            sub.subscribe("/links/", None, lambda t, m, r: got.append(t), prefix=True)
            assert spin_until([pn, sub], lambda: pub.subscribers == 1 and other.subscribers == 0)
            raw.connect(pn.endpoint)
            assert spin_until([pn], lambda: pub.subscribers == 2 and other.subscribers == 1)
            for i in range(3):
                pub.publish(examples.channel_state(seq=i))
                other.publish(examples.lidar_scan(seq=i, n_points=10))
            assert spin_until([sub, pn], lambda: len(got) == 3)
            assert got == ["/links/A-B/channel"] * 3 and sub.subs["/links/"].dropped == 0
            topics = set()
            while raw.poll(500):
                topics.add(raw.recv_multipart()[0])
                if len(topics) == 2:
                    break
            assert topics == {b"/links/A-B/channel", b"/Car1/lidar"}
    finally:
        ctx.destroy(0)


def test_master_answers_prefix_subscriptions_with_every_matching_publisher():
    reg = master.Registry()
    reg.handle({"op": "heartbeat", "id": "p-1", "node": "p", "endpoint": "tcp://x:1",
                "pubs": {"/links/A-B/channel": {"type": "ChannelState"}, "/Car1/lidar": {"type": "LidarScan"}}}, 0)
    rep = reg.handle({"op": "heartbeat", "id": "s-1", "node": "s",
                      "subs": {"/links/": {"prefix": True}, "": {"prefix": True}, "/links/": {"prefix": True},
                               "/links": {}}}, 0)
    assert [e["endpoint"] for e in rep["publishers"]["/links/"]] == ["tcp://x:1"]
    assert [e["endpoint"] for e in rep["publishers"][""]] == ["tcp://x:1"]
    assert rep["publishers"]["/links"] == []  # not a prefix subscription: the exact name only


# ---------------------------------------------------------------- 9. the launcher
def test_respawn_backs_off_gives_up_and_resets_after_a_stable_run():
    from runtime.launcher import RespawnPolicy
    p = RespawnPolicy(delay=0.5, max_count=4, max_delay=3.0, reset_s=10.0)
    assert [p.on_crash(1.0) for _ in range(5)] == [0.5, 1.0, 2.0, 3.0, None]
    p = RespawnPolicy(delay=0.5, max_count=3, max_delay=30.0, reset_s=10.0)
    assert [p.on_crash(1.0), p.on_crash(1.0), p.on_crash(60.0), p.on_crash(1.0)] == [0.5, 1.0, 0.5, 1.0]
    unlimited = RespawnPolicy(delay=0.0, max_count=0, max_delay=30.0, reset_s=10.0)
    assert all(unlimited.on_crash(0.1) == 0.0 for _ in range(100))


def _launch(tmp_path, text, timeout):
    f = tmp_path / "l.yaml"
    f.write_text(text)
    e = dict(env(), SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    return subprocess.run([sys.executable, "-m", "runtime.cli", "launch", str(f)], env=e, capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def test_a_crash_looping_node_is_given_up_and_the_launch_ends(tmp_path):
    r = _launch(tmp_path, """
nodes:
  - node: synthetic_lidar
    name: crashy
    params: {vehicles: [Car1], rate_hz: 100, n_points: 10, crash_after: 1}
    respawn: true
    respawn_delay: 0.05
    respawn_max: 3
""", timeout=60)
    out = r.stdout
    assert out.count("respawning crashy") == 3, out
    assert [line.split("restart in ")[1].split(" s")[0] for line in out.splitlines() if "restart in" in line] == \
        ["0.05", "0.10", "0.20"]
    assert "giving up" in out and "all nodes have exited" in out
    assert r.returncode == 1


def test_launch_ends_when_every_node_has_finished_even_with_its_own_master(tmp_path):
    r = _launch(tmp_path, """
master: auto
nodes:
  - node: synthetic_lidar
    name: short
    params: {vehicles: [Car1], rate_hz: 50, n_points: 10, frames: 5}
""", timeout=60)
    assert "all nodes have exited" in r.stdout and r.returncode == 0, r.stdout + r.stderr


# ---------------------------------------------------------------- CLI help
def test_cli_help_prints_each_default_once():
    import argparse
    from runtime.cli import build_parser
    checked = 0
    for command in ("dataset", "train", "evaluate", "export"):
        parser = build_parser(command)
        stack = [parser]
        while stack:
            p = stack.pop()
            fmt = p._get_formatter()
            for action in p._actions:
                if isinstance(action, argparse._SubParsersAction):
                    stack.extend(action.choices.values())
                    continue
                if action.help and action.help is not argparse.SUPPRESS:
                    text = fmt._expand_help(action).lower()
                    assert text.count("(default") <= 1, f"{command} {action.option_strings}: {text}"
                    checked += 1
    assert checked > 10
