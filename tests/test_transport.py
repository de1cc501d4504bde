"""Transport: discovery through the master, latest-frame sensor topics, bad messages, size limit."""
import os
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import pytest
import zmq

import msgs
from msgs import examples
from runtime import master, transport
from runtime.introspect import topics_table

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(120)  # every test here is bounded, even if a process hangs


def spin_until(nodes, cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for n in nodes:
            n.spin_once(0.01)
        if cond():
            return True
    return False


def connect(pub_node, pub, sub_node):
    assert spin_until([pub_node, sub_node], lambda: pub.subscribers > 0), "subscriber never joined"


def test_subscriber_finds_a_publisher_that_starts_later(bus):
    got = []
    with transport.Node("sub") as sub:
        sub.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m))
        for _ in range(5):
            sub.spin_once(0.02)
        with transport.Node("pub") as pn:
            pub = pn.advertise("/links/A-B/channel", "ChannelState")
            connect(pn, pub, sub)
            for i in range(3):
                pub.publish(examples.channel_state("A-B", seq=i))
            assert spin_until([sub], lambda: len(got) == 3)
    assert [m.header.seq for m in got] == [0, 1, 2]
    assert all(m.header.pub_time_ns > 0 for m in got)


def test_latest_topic_keeps_the_newest_and_counts_drops(bus):
    got = []
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/Car1/lidar", "LidarScan")
        sub.subscribe("/Car1/lidar", "LidarScan", lambda t, m, r: got.append(m.header.seq), latest=True)
        connect(pn, pub, sub)
        for i in range(10):
            pub.publish(examples.lidar_scan(seq=i, n_points=100))
        time.sleep(0.2)  # all ten are queued before the subscriber looks
        sub.spin_once(0.1)
        assert got == [9]
        assert sub.subs["/Car1/lidar"].dropped == 9 and sub.subs["/Car1/lidar"].received == 10


def test_reliable_topic_delivers_everything_in_order(bus):
    got = []
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/links/A-B/density", "ScattererMap")
        sub.subscribe("/links/A-B/density", "ScattererMap", lambda t, m, r: got.append(m.header.seq))
        connect(pn, pub, sub)
        for i in range(20):
            pub.publish(examples.scatterer_map("A-B", seq=i))
        assert spin_until([sub], lambda: len(got) == 20)
        assert got == list(range(20)) and sub.subs["/links/A-B/density"].dropped == 0


def _raw_publisher(ctx, bus, node_id, topic, msg_type):
    """A raw XPUB announced to the master like a node would: another client's publisher."""
    raw = ctx.socket(zmq.XPUB)
    raw.setsockopt(zmq.LINGER, 0)
    raw.bind("tcp://127.0.0.1:0")
    master.request({"op": "heartbeat", "id": node_id, "node": "raw", "pid": 0,
                    "endpoint": raw.getsockopt_string(zmq.LAST_ENDPOINT),
                    "pubs": {topic: {"type": msg_type}}, "subs": {}}, bus)
    return raw


def test_malformed_and_wrong_version_are_counted_skipped_and_visible(bus):
    got = []
    ctx = zmq.Context()
    raw = _raw_publisher(ctx, bus, "raw-1", "/links/A-B/channel", "ChannelState")
    try:
        with transport.Node("sub") as sub:
            sub.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m.header.seq))
            assert spin_until([sub], lambda: raw.poll(0) != 0)
            raw.recv()  # the subscription
            time.sleep(0.05)
            wrong = msgpack.unpackb(msgs.encode(examples.channel_state(seq=1)), raw=False)
            wrong["_v"] = 99
            topic = b"/links/A-B/channel"
            raw.send_multipart([topic, b"\xc1garbage"])
            raw.send_multipart([topic, msgpack.packb(wrong, use_bin_type=True)])
            raw.send_multipart([topic, msgs.encode(examples.lidar_scan())])  # wrong type
            raw.send_multipart([topic, b"a", b"b"])  # three frames
            raw.send_multipart([topic, msgs.encode(examples.channel_state(seq=7))])
            assert spin_until([sub], lambda: got == [7])
            st = sub.subs["/links/A-B/channel"]
            assert st.malformed == 4 and st.received == 5
            # the counter reaches `somv2v topic list` through the heartbeat
            sub._next_heartbeat = 0
            assert spin_until([sub], lambda: topics_table(master.request({"op": "list"}, bus)["nodes"])
                              ["/links/A-B/channel"]["malformed"] == 4)
    finally:
        ctx.destroy(0)


def test_oversize_message_is_refused_and_counted(bus, monkeypatch):
    monkeypatch.setenv("SOMV2V_MAX_MESSAGE_BYTES", "50000")
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/Car1/lidar", "LidarScan")
        assert not pub.publish(examples.lidar_scan(n_points=100))  # nobody listens: not even encoded
        assert pn.pubs["/Car1/lidar"].unheard == 1 and pn.pubs["/Car1/lidar"].sent == 0
        sub.subscribe("/Car1/lidar", "LidarScan")
        connect(pn, pub, sub)
        assert pub.publish(examples.lidar_scan(n_points=100))
        assert not pub.publish(examples.lidar_scan(n_points=10000))  # 120 kB
        assert pn.pubs["/Car1/lidar"].oversize == 1 and pn.pubs["/Car1/lidar"].sent == 1


def test_remap_renames_the_topic(bus):
    got = []
    with transport.Node("pub", remaps={"/Car1/lidar": "/sim/Car1/lidar"}) as pn, transport.Node("sub") as sub:
        pub = pn.advertise("/Car1/lidar", "LidarScan")
        assert pub.topic == "/sim/Car1/lidar"
        sub.subscribe("/sim/Car1/lidar", "LidarScan", lambda t, m, r: got.append(t))
        connect(pn, pub, sub)
        pub.publish(examples.lidar_scan())
        assert spin_until([sub], lambda: got == ["/sim/Car1/lidar"])


def test_prefix_topics_do_not_leak(bus):
    got = []
    with transport.Node("pub") as pn, transport.Node("sub") as sub:
        long = pn.advertise("/Car1/lidar_raw", "LidarScan")
        short = pn.advertise("/Car1/lidar", "LidarScan")
        sub.subscribe("/Car1/lidar", "LidarScan", lambda t, m, r: got.append(m.header.seq))
        connect(pn, short, sub)
        long.publish(examples.lidar_scan(seq=1))
        short.publish(examples.lidar_scan(seq=2))
        assert spin_until([sub], lambda: got == [2])
        time.sleep(0.05)
        sub.spin_once(0.05)
        assert got == [2]


def test_env_config_errors_are_clear(monkeypatch):
    from runtime import config
    monkeypatch.setenv("SOMV2V_MASTER_URI", "http://x")
    with pytest.raises(config.ConfigError, match="SOMV2V_MASTER_URI"):
        config.master_uri()
    monkeypatch.setenv("SOMV2V_MAX_MESSAGE_BYTES", "lots")
    with pytest.raises(config.ConfigError, match="positive integer"):
        config.max_message_bytes()
    monkeypatch.setenv("SOMV2V_BIND_HOST", "0.0.0.0")
    monkeypatch.delenv("SOMV2V_ADVERTISE_HOST", raising=False)
    with pytest.raises(config.ConfigError, match="ADVERTISE"):
        config.advertise_host()


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_master_registry_expires_silent_nodes_and_replaces_dead_respawned_ones():
    reg = master.Registry()
    host = reg.host
    reg.handle({"op": "heartbeat", "id": "a-1", "node": "a", "pid": _dead_pid(), "host": host,
                "endpoint": "tcp://x:1", "pubs": {"/t": {"type": "LidarScan"}}}, 0.0)
    assert reg.handle({"op": "heartbeat", "id": "b-1", "node": "b", "subs": {"/t": {}}}, 0.5)["publishers"] == \
        {"/t": [{"node": "a", "endpoint": "tcp://x:1", "type": "LidarScan"}]}
    # the respawn: same name, same host, the old pid is gone -> replaced at once
    reg.handle({"op": "heartbeat", "id": "a-2", "node": "a", "pid": os.getpid(), "host": host,
                "endpoint": "tcp://x:2", "pubs": {"/t": {}}}, 1.0)
    assert [r["endpoint"] for r in reg.publishers(["/t"])["/t"]] == ["tcp://x:2"]
    reg.expire(1.0 + master.EXPIRY_S + 0.1)
    assert reg.nodes == {}
    assert reg.handle({"op": "nope"}, 0)["ok"] is False


PUBLISHER = """
import sys, time
from msgs import examples
from runtime import transport
n = transport.Node("chan")
pub = n.advertise("/links/A-B/channel", "ChannelState")
print(n.endpoint, flush=True)
seq = int(sys.argv[1])
while True:
    n.spin_once(0.02)
    if pub.subscribers:
        pub.publish(examples.channel_state("A-B", seq=seq))
"""


def test_subscriber_follows_a_respawned_publisher_to_its_new_port(bus):
    got = []
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with transport.Node("sub") as sub:
        sub.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m.header.seq))
        first = subprocess.Popen([sys.executable, "-c", PUBLISHER, "1"], env=env, stdout=subprocess.PIPE, text=True)
        second = None
        try:
            old_ep = first.stdout.readline().strip()
            assert spin_until([sub], lambda: 1 in got, 20)
            first.kill()  # dies without saying bye (a crash)
            first.wait()
            second = subprocess.Popen([sys.executable, "-c", PUBLISHER, "2"], env=env, stdout=subprocess.PIPE,
                                      text=True)
            new_ep = second.stdout.readline().strip()
            assert new_ep != old_ep
            # the master replaces the dead record at once; the subscriber learns it on its next heartbeat
            assert spin_until([sub], lambda: 2 in got, 20)
            assert spin_until([sub], lambda: sub.subs["/links/A-B/channel"].endpoints == {new_ep}, 10)
        finally:
            for p in (first, second):
                if p is not None:
                    p.kill()
                    p.wait()


def test_two_publishers_of_a_sensor_topic_are_both_delivered_and_not_counted_as_drops(bus, caplog, monkeypatch):
    """Review, nineteenth session: a second /Car1/lidar publisher (a duplicate driver, a bag played beside the
    live sensor) whose stale scan arrived right after each live one replaced it in the latest-only drain, so
    the live stream was lost (the stale one was then rejected by its stamp), and the two publishers'
    interleaved seqs counted thousands of drops."""
    monkeypatch.setattr(transport, "SEVERAL_PUBLISHERS_WARN_S", 0.0)
    got = []
    with transport.Node("live") as a, transport.Node("stale") as b, transport.Node("sub") as sub:
        pa, pb = a.advertise("/Car1/lidar", "LidarScan"), b.advertise("/Car1/lidar", "LidarScan")
        sub.subscribe("/Car1/lidar", "LidarScan", lambda t, m, r: got.append(m.header.stamp_ns), latest=True)
        assert spin_until([a, b, sub], lambda: pa.subscribers > 0 and pb.subscribers > 0
                          and len(sub.subs["/Car1/lidar"].endpoints) == 2)
        for k in range(20):
            pa.publish(examples.lidar_scan("Car1", seq=1000 + k, n_points=10, stamp_ns=(100 + k) * 10**8))
            pb.publish(examples.lidar_scan("Car1", seq=k, n_points=10, stamp_ns=k * 10**8))
            time.sleep(0.02)     # both queued before the subscriber drains
            for n in (a, b):
                n.spin_once(0)
            with caplog.at_level("WARNING", logger="transport"):
                sub.spin_once(0.05)
        spin_until([a, b, sub], lambda: len(got) >= 40, timeout=2)
    live = [t for t in got if t >= 100 * 10**8]
    assert len(live) == 20, got                         # before: most of them replaced by the stale copy
    assert sub.subs["/Car1/lidar"].dropped == 0         # before: ~1000 a pair of messages
    assert "/Car1/lidar has 2 publishers" in caplog.text


def test_a_malformed_message_is_not_also_counted_as_dropped_and_each_kind_of_reason_is_logged(bus, caplog):
    """A client probe (22nd session): every malformed message also showed as `dropped` (its seq was a gap before
    the next good one), and past the first three only every 100th reason was logged, whatever its kind."""
    import logging
    got = []
    ctx = zmq.Context()
    raw = _raw_publisher(ctx, bus, "raw-2", "/Car1/lidar", "LidarScan")
    try:
        with transport.Node("sub") as sub, caplog.at_level(logging.WARNING, logger="transport"):
            sub.subscribe("/Car1/lidar", "LidarScan", lambda t, m, r: got.append(m.header.seq))
            assert spin_until([sub], lambda: raw.poll(0) != 0)
            raw.recv()
            time.sleep(0.05)
            topic = b"/Car1/lidar"

            def good(seq):
                raw.send_multipart([topic, msgs.encode(examples.lidar_scan(seq=seq, n_points=5))])

            def bad(seq, key, value):
                o = msgpack.unpackb(msgs.encode(examples.lidar_scan(seq=seq, n_points=5)), raw=False)
                o[key] = value
                raw.send_multipart([topic, msgpack.packb(o, use_bin_type=True)])

            good(0)
            assert spin_until([sub], lambda: got == [0])
            for s in (1, 2, 3, 4):           # four of one kind ...
                bad(s, "extra", 1)
            bad(5, "_v", 2)                  # ... then two of others
            bad(6, "snapshot", "x")
            good(7)
            assert spin_until([sub], lambda: got == [0, 7])
            good(9)                          # a real loss: seq 8 never sent
            assert spin_until([sub], lambda: got == [0, 7, 9])
            st = sub.subs["/Car1/lidar"]
            assert st.malformed == 6
            assert st.dropped == 1, st.dropped   # seq 8 only, not the six malformed ones
            lines = [r.getMessage() for r in caplog.records if "skipped malformed" in r.getMessage()]
            assert any("schema version" in x for x in lines), lines
            assert any("snapshot" in x for x in lines), lines
            assert len(lines) == 5, lines        # #1-3 (first kind), then the first of each other kind
    finally:
        ctx.destroy(0)


def test_a_flood_of_distinct_subscriptions_costs_bounded_work_a_poll_and_bounded_memory(bus, monkeypatch):
    """A fault probe (22nd session): ~100k distinct subscriptions from one raw peer froze channel_0 for good
    (every event recounted every topic over every prefix; its heartbeats stopped, the master dropped it, the
    launcher saw it alive). Now: at most SUB_EVENTS_PER_POLL events a poll, at most MAX_PREFIXES prefixes kept,
    the real subscription still honoured, and the peer's disconnect undoes exactly what it did."""
    monkeypatch.setattr(transport, "MAX_PREFIXES", 1000)
    monkeypatch.setattr(transport, "SUB_EVENTS_PER_POLL", 500)
    ctx = zmq.Context()
    try:
        with transport.Node("pub") as node:
            chan = node.advertise("/links/A-B/channel", "ChannelState")
            node.advertise("/Car1/lidar", "LidarScan")
            raw = ctx.socket(zmq.XSUB)
            raw.setsockopt(zmq.LINGER, 0)
            raw.setsockopt(zmq.SNDHWM, 0)     # queue every subscription (the pipe's high-water mark drops them)
            raw.connect(node.endpoint)
            raw.send(b"\x01/links/")
            seen = []

            def spin():
                before = len(node._subscriptions) + node.counters.get("subscriptions_ignored", 0)
                node.spin_once(0.01)
                seen.append(len(node._subscriptions) + node.counters.get("subscriptions_ignored", 0) - before)
            for i in range(3000):
                raw.send(b"\x01/zz/" + str(i).encode())
                if i % 700 == 699:
                    spin()
            end = time.monotonic() + 20
            while len(node._subscriptions) < 1000 or node.counters.get("subscriptions_ignored", 0) < 2001:
                spin()
                assert time.monotonic() < end, (len(node._subscriptions), node.counters)
            assert max(seen) <= 500, max(seen)             # bounded work a poll
            assert len(node._subscriptions) == 1000         # bounded memory; the rest counted
            assert node.counters["subscriptions_ignored"] == 2001
            assert chan.subscribers == 1 and node.pubs["/Car1/lidar"].subscribers == 0
            assert node.subscriptions_unsure
            # a real subscriber that comes during the flood is counted (a prefix that covers one of our topics
            # is always kept: review, 22nd session, it was ignored at the cap and starved for good) ...
            real = ctx.socket(zmq.SUB)
            real.setsockopt(zmq.LINGER, 0)
            real.connect(node.endpoint)
            real.setsockopt(zmq.SUBSCRIBE, b"/Car1/lidar")
            real.setsockopt(zmq.SUBSCRIBE, b"/late/topic")   # ... and one for a topic not advertised yet is
            end = time.monotonic() + 10                     # ignored, but then sent to anyway (unsure counts)
            while node.pubs["/Car1/lidar"].subscribers < 1:
                node.spin_once(0.01)
                assert time.monotonic() < end
            for _ in range(20):
                node.spin_once(0.01)
            late = node.advertise("/late/topic", "LidarScan")
            assert late.subscribers == 0 and late.publish(examples.lidar_scan(n_points=5))
            assert real.poll(5000) and real.recv_multipart()[0] == b"/late/topic"
            real.close()
            raw.close()                                     # the peer goes: libzmq unsubscribes all it sent
            end = time.monotonic() + 20
            while node._subscriptions:
                node.spin_once(0.05)
                assert time.monotonic() < end, len(node._subscriptions)
            assert chan.subscribers == 0 and node.pubs["/Car1/lidar"].subscribers == 0
    finally:
        ctx.destroy(0)


@pytest.mark.parametrize("uri", ["tcp://nohost", "tcp://127.0.0.1", "tcp://127.0.0.1:99999", "tcp://:5", "ipc://"])
def test_a_master_uri_without_a_usable_port_is_one_line_not_a_traceback(monkeypatch, capsys, uri):
    """A fault probe (22nd session): tcp://nohost was a ZMQError traceback in every tool; port 99999 bound 34463."""
    from runtime import config
    from tests.test_bad_input_cli import one_line_error
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    with pytest.raises(config.ConfigError, match="SOMV2V_MASTER_URI"):
        config.master_uri()
    one_line_error(capsys, ["node", "list"], "SOMV2V_MASTER_URI")


@pytest.mark.parametrize("host", ["nohost", "", "10.255.255.1"])
def test_a_bind_host_that_cannot_be_bound_is_a_configuration_error(monkeypatch, host):
    """SOMV2V_BIND_HOST=nohost: every publisher died with a ZMQError traceback (exit 1), respawned forever."""
    from runtime import config
    monkeypatch.setenv("SOMV2V_BIND_HOST", host)
    monkeypatch.setenv("SOMV2V_MASTER_URI", "tcp://127.0.0.1:1")
    with transport.Node("pub") as node:
        with pytest.raises(config.ConfigError, match="SOMV2V_BIND_HOST"):
            node.advertise("/Car1/lidar", "LidarScan")


@pytest.mark.parametrize("latest", [True, False])
def test_a_dead_publishers_port_taken_by_another_process_does_not_feed_the_subscriber(bus, monkeypatch, latest):
    """A restart probe (23rd session): a subscriber stayed connected to a publisher that had gone (by design:
    libzmq may abort on a disconnect mid-message), and the OS gave its port to another graph's lidar_sim: scar
    read that graph's scans for minutes, with `topic list` showing no publisher. A publisher not listed by the
    master for GONE_S is now left, by replacing the SUB socket."""
    monkeypatch.setattr(transport, "GONE_S", 1.0, raising=False)   # (raising: the test runs on the code before)
    sub = transport.Node("s")
    sub.subscribe("/Car1/lidar", "LidarScan", latest=latest)
    sub.subscribe("/Car2/lidar", "LidarScan", latest=latest)
    keep = transport.Node("keep")           # a publisher that stays: still heard after the socket is replaced
    keep_pub = keep.advertise("/Car2/lidar", "LidarScan")
    p1 = transport.Node("p1")
    pub = p1.advertise("/Car1/lidar", "LidarScan")
    port = int(p1.endpoint.rsplit(":", 1)[1])

    def spin(seconds, send):
        got = {"p1": 0, "intruder": 0, "keep": 0}
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end:
            k += 1
            send(k)
            s = examples.lidar_scan("Car2", seq=k, n_points=10)
            keep_pub.publish(s)
            keep.spin_once(0)
            if p1 is not None and not p1.stopped:
                p1.spin_once(0)
            for topic, msg, _ in sub.poll(0.02):
                got["keep" if topic == "/Car2/lidar" else "intruder" if msg.snapshot >= 10**6 else "p1"] += 1
        return got

    got = spin(3.0, lambda k: pub.publish(examples.lidar_scan("Car1", seq=k, n_points=10)))
    assert got["p1"] > 0 and got["keep"] > 0
    p1.close()                              # gone (its bye: the master lists it no more)
    ctx = zmq.Context.instance()
    x = ctx.socket(zmq.XPUB)
    x.setsockopt(zmq.LINGER, 0)
    end = time.monotonic() + 5
    while True:                             # another process takes the port (once p1's socket has let it go)
        try:
            x.bind(f"tcp://127.0.0.1:{port}")
            break
        except zmq.ZMQError:
            assert time.monotonic() < end
            time.sleep(0.05)

    def intrude(k):
        s = examples.lidar_scan("Car1", seq=k, n_points=10)
        s.snapshot = 10**6 + k
        s.header.pub_time_ns = time.time_ns()
        x.send_multipart([b"/Car1/lidar", msgs.encode(s)])
    try:
        spin(3.0, intrude)                  # the window: GONE_S and a heartbeat or two
        after = spin(3.0, intrude)
    finally:
        x.close(0)
        sub.close()
        keep.close()
    assert after["intruder"] == 0 and after["keep"] > 0, after
