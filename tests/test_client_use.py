"""runtime.client as users use it from their own process (a probe of the nineteenth session): threads sharing one
Subscriber, recv(0) as a non-blocking look, close() from another thread, fork(), a prefix with a type, a topic
name the master refuses, odd heartbeats from foreign clients, and the topic tools' options. Each case here
failed before: a heap corruption (abort), nothing received, a raw ZMQError, a hang, warnings of "malformed"
messages that were not, a whole node refused by the master, a traceback in `somv2v topic list`."""
import collections
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from msgs import examples
from runtime import transport
from runtime.client import Subscriber
from runtime.config import ConfigError

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(120)


class Source:
    """A publisher node spun in a thread of its own: ChannelStates on /links/A-B/channel (and, with extra, a
    ScattererMap beside each on /links/A-B/density)."""

    def __init__(self, extra=False, period_s=0.002):
        self.node = transport.Node("source")
        self.pub = self.node.advertise("/links/A-B/channel", "ChannelState")
        self.extra = self.node.advertise("/links/A-B/density", "ScattererMap") if extra else None
        self.period_s, self.sent, self.stop = period_s, 0, threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def _run(self):
        while not self.stop.is_set():
            self.node.spin_once(0)
            if self.pub.subscribers:
                self.pub.publish(examples.channel_state(seq=self.sent))
                if self.extra is not None:
                    self.extra.publish(examples.scatterer_map(seq=self.sent))
                self.sent += 1
            time.sleep(self.period_s)

    def close(self):
        self.stop.set()
        self.th.join(5)
        self.node.close()


def test_recv_0_looks_without_waiting_and_connects_on_its_own(bus):
    src = Source()
    try:
        with Subscriber(["/links/A-B/channel"], "ChannelState") as sub:
            got, end = 0, time.monotonic() + 10
            while got < 20 and time.monotonic() < end:   # a game loop: recv(0) each tick, no wait_connected
                t = time.monotonic()
                got += sub.recv(0) is not None
                assert time.monotonic() - t < 0.05     # never waits
                time.sleep(0.005)
            assert got >= 20 and sub.connected()       # before: 0, and never connected
            assert sub.recv(-1) is not None or sub.recv(0.5) is not None   # negative = 0
        with pytest.raises(RuntimeError, match="closed"):
            sub.recv(0)                                   # before: None
    finally:
        src.close()


def test_threads_sharing_one_subscriber_take_turns(bus):
    """Before: three threads in recv() on one Subscriber corrupted the heap (malloc abort) within seconds; here in
    a child process, so that such an abort fails the test instead of killing the test run."""
    child = textwrap.dedent(f"""
        import sys, threading, time
        sys.path.insert(0, {str(ROOT)!r})
        from tests.test_client_use import Source
        from runtime.client import Subscriber
        src = Source(period_s=0.0005)
        sub = Subscriber(["/links/A-B/channel"], "ChannelState", master_uri={bus!r})
        got, stop = [], time.monotonic() + 3
        def reader():
            while time.monotonic() < stop:
                r = sub.recv(0.01)
                if r is not None:
                    got.append(r[1].header.seq)
        ths = [threading.Thread(target=reader) for _ in range(3)]
        [t.start() for t in ths]
        [t.join() for t in ths]
        src.close()
        print(len(got), len(set(got)), sub.stats["/links/A-B/channel"]["dropped"])
        sub.close()
    """)
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, SOMV2V_MASTER_URI=bus))
    assert r.returncode == 0, r.stderr[-3000:]
    n, distinct, dropped = map(int, r.stdout.split())
    assert n > 500 and distinct == n and dropped == 0, r.stdout   # every message once, to one of the threads


def test_close_from_another_thread_ends_a_blocking_iteration_cleanly(bus):
    sub = Subscriber(["/links/nobody/channel"], "ChannelState")
    out = {}

    def reader():
        try:
            out["items"] = list(sub)    # blocks: nothing is published
        except Exception as exc:         # before: ZMQError('Socket operation on non-socket')
            out["exc"] = exc
    th = threading.Thread(target=reader)
    th.start()
    time.sleep(0.3)
    sub.close()
    th.join(5)
    assert not th.is_alive() and out == {"items": []}, out


def test_a_subscriber_inherited_across_fork_raises_instead_of_hanging(bus):
    sub = Subscriber(["/links/A-B/channel"], "ChannelState")
    status, text = _recv_in_forked_child(sub, 2)
    sub.close()
    assert status == 0 and "fork" in text and "make a new one" in text, text


def _recv_in_forked_child(sub, timeout_s):
    """(wait status, what sub.recv(timeout_s) raised or "no error") in a forked child, which also closes it.
    The child has 5 s: before the fix it hung in poll for ever; then it dies, and the test fails, instead."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:   # the child: one line back through the pipe, then out without the parent's cleanup
        import signal
        signal.alarm(5)
        try:
            sub.recv(timeout_s)
            msg = b"no error"
        except RuntimeError as exc:
            msg = str(exc).encode()
        except BaseException as exc:  # noqa: BLE001
            msg = repr(exc).encode()
        sub.close()
        os.write(w, msg[:500])
        os._exit(0)
    os.close(w)
    _, status = os.waitpid(pid, 0)
    text = os.read(r, 1000).decode()
    os.close(r)
    return status, text


def test_a_prefix_with_a_type_skips_the_other_types_without_calling_them_malformed(bus, caplog):
    src = Source(extra=True)
    try:
        with caplog.at_level("WARNING", logger="transport"):
            with Subscriber(["/links/"], "ChannelState", prefix=True) as sub:
                got = [sub.recv(5) for _ in range(30)]
                st = sub.node.subs["/links/"]
                assert all(g is not None and type(g[1]).__name__ == "ChannelState" for g in got)
                assert st.malformed == 0 and st.other_type > 0      # before: every ScattererMap malformed
                # in the client's own stats too (before: received/dropped/malformed only; 23rd session)
                assert sub.stats["/links/"]["other_type"] == st.other_type
        assert "malformed" not in caplog.text
    finally:
        src.close()


def test_a_topic_name_the_master_would_refuse_is_refused_at_the_call(bus):
    with pytest.raises(ConfigError, match="at most 200 characters"):
        Subscriber(["/links/A-B/channel", "/" + "x" * 200])   # before: the valid topic got nothing either
    with transport.Node("n") as n:
        with pytest.raises(ConfigError, match="at most 200"):
            n.advertise("/" + "y" * 300, "ChannelState")


def test_heartbeats_with_odd_counters_are_refused_and_topic_list_survives(bus):
    """A foreign client's heartbeat with "sent": null was accepted and `somv2v topic list` then crashed for
    everyone with a TypeError traceback."""
    import msgpack
    import zmq
    from runtime.introspect import topics_table
    base = {"op": "heartbeat", "id": "x-1", "node": "x", "pid": 1, "endpoint": "tcp://127.0.0.1:1"}
    bad = [{"pubs": {"/foo": {"type": "ChannelState", "sent": None}}},
           {"pubs": {"/foo": {"type": 5, "sent": 1}}},
           {"subs": {"/foo": {"type": None, "received": -3}}},
           {"counters": {"rejected": "many"}}]
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(bus)
    try:
        for extra in bad:
            s.send_multipart([b"", msgpack.packb({**base, **extra})])
            assert s.poll(3000)
            rep = msgpack.unpackb(s.recv_multipart()[-1])
            assert not rep.get("ok") and "should be" in rep.get("error", ""), (extra, rep)
    finally:
        s.close()
    # an older master's table with such values: the table shows them as 0 instead of raising
    table = topics_table([{"node": "x", "pubs": {"/foo": {"type": 5, "sent": None}},
                           "subs": {"/foo": {"received": "3"}}}])
    assert table["/foo"]["sent"] == 0 and table["/foo"]["type"] is None
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "topic", "list"], capture_output=True, text=True,
                       cwd=ROOT, timeout=60, env=dict(os.environ, SOMV2V_MASTER_URI=bus))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr


def test_derived_topics_number_their_own_messages(bus):
    """msgs/README.md: header.seq increases by one per message of a topic. Scar and channel copied the Tx scan's
    seq, so each frame they skipped looked like a message the bus had lost (`dropped` of 125 on a link that lost
    none); renumber=True is what they publish with now."""
    with transport.Node("pub") as pn, transport.Node("sub") as sn:
        pub = pn.advertise("/links/A-B/channel", "ChannelState")
        got = []
        sn.subscribe("/links/A-B/channel", "ChannelState", lambda t, m, r: got.append(m.header.seq))
        end = time.monotonic() + 5
        while not pub.subscribers and time.monotonic() < end:
            pn.spin_once(0.01)
            sn.spin_once(0.01)
        for scan_seq in (7, 9, 15, 16):   # frames 8 and 10-14 skipped upstream
            pub.publish(examples.channel_state(seq=scan_seq), renumber=True)
        end = time.monotonic() + 5
        while len(got) < 4 and time.monotonic() < end:
            sn.spin_once(0.02)
        assert got == [0, 1, 2, 3] and sn.subs["/links/A-B/channel"].dropped == 0


def test_the_channel_node_numbers_its_states_whatever_the_maps_seqs(bus):
    """The node itself, in a process of its own: maps of link Car1-Car2 whose seqs skip (frames scar passed
    over) give ChannelStates numbered 0, 1, 2, ..."""
    env = dict(os.environ, SOMV2V_MASTER_URI=bus)
    p = subprocess.Popen([sys.executable, "-m", "runtime.runner", "channel", "links:=[Car1-Car2]",
                          "scatterers:=false"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        with transport.Node("maps") as pn, transport.Node("sub") as sn:
            pub = pn.advertise("/links/Car1-Car2/density", "ScattererMap")
            got = []
            sn.subscribe("/links/Car1-Car2/channel", "ChannelState", lambda t, m, r: got.append(m.header.seq))
            end = time.monotonic() + 60
            while not (pub.subscribers and sn.subs["/links/Car1-Car2/channel"].endpoints):
                assert time.monotonic() < end and p.poll() is None, "the channel node did not come up"
                pn.spin_once(0.02)
                sn.spin_once(0.02)
            for seq in (7, 9, 15, 16, 24):
                m = examples.scatterer_map("Car1-Car2", seq=seq)
                m.tx_pose[:], m.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
                m.tx_velocity[:], m.rx_velocity[:] = 0.0, 0.0
                pub.publish(m)
                end = time.monotonic() + 10
                n = len(got)
                while len(got) == n and time.monotonic() < end:
                    pn.spin_once(0.01)
                    sn.spin_once(0.01)
        # the first may be missed (the subscription can still be on its way: ZeroMQ's slow joiner); what comes
        # is consecutive. Before: 7, 9, 15, 16, 24, and `dropped` 19 at the subscriber
        assert len(got) >= 4 and got == list(range(got[0], got[0] + len(got))) and got[0] <= 1, got
    finally:
        p.terminate()
        p.wait(10)


@pytest.mark.parametrize("argv, needle", [
    (["topic", "echo", "/x", "--timeout", "-1"], "--timeout -1"),
    (["topic", "hz", "/x", "--duration", "-1"], "--duration -1"),
    (["topic", "hz", "/x", "--window", "0"], "--window 0"),
])
def test_topic_tools_refuse_negative_seconds(bus, argv, needle):
    r = subprocess.run([sys.executable, "-m", "runtime.cli", *argv], capture_output=True, text=True, cwd=ROOT,
                       timeout=60, env=dict(os.environ, SOMV2V_MASTER_URI=bus))
    err = r.stderr.strip()
    assert r.returncode == 2 and needle in err and len(err.splitlines()) == 1, err


def test_fork_while_another_thread_waits_in_recv_still_raises_in_the_child(bus):
    """Review: the pid check ran under the lock, and a parent thread blocked in recv() holds it at fork(), so
    the child waited on it for ever."""
    sub = Subscriber(["/links/A-B/channel"], "ChannelState")
    th = threading.Thread(target=lambda: list(sub), daemon=True)
    th.start()
    time.sleep(0.2)
    status, text = _recv_in_forked_child(sub, 0.2)
    sub.close()
    th.join(5)
    assert status == 0 and "fork" in text, (status, text)


def test_subscribers_dropped_without_close_give_their_share_of_the_context_back(bus):
    import gc
    base = transport._SharedContext.nodes()
    for _ in range(20):
        s = Subscriber(["/links/A-B/channel"], "ChannelState")
        del s
    gc.collect()
    assert transport._SharedContext.nodes() == base   # before: 20 more, and the descriptor check counted them


def test_an_endpoint_not_connected_for_want_of_descriptors_is_not_reported_connected(bus, monkeypatch):
    src = Source()
    try:
        with Subscriber(["/links/A-B/channel"], "ChannelState") as sub:
            monkeypatch.setattr(transport, "_descriptors", lambda: (1010, 1024))   # 14 left: below the reserve
            assert not sub.wait_connected(1.5)          # before: True, and nothing ever came
            assert sub.node.counters.get("no_descriptors", 0) >= 1
            monkeypatch.setattr(transport, "_descriptors", lambda: (20, 1024))
            assert sub.wait_connected(5) and sub.recv(5) is not None   # tried again with the next reply
    finally:
        src.close()


def test_a_node_made_later_reads_the_curve_allow_list_again(monkeypatch, tmp_path):
    """Review: with one authenticator per shared context, a key added to the directory after the first Node
    was made was never admitted by the process's later Nodes (each Node used to load the list itself)."""
    calls = []

    class FakeAuth:
        def configure_curve(self, domain, location):
            calls.append(location)

        def stop(self):
            pass

    class Keys:
        directory = tmp_path

    monkeypatch.setattr(transport.curve, "start_authenticator", lambda ctx, keys: FakeAuth())
    k1, _ = transport._SharedContext.acquire(Keys())
    k2, _ = transport._SharedContext.acquire(Keys())
    assert k1 == k2 and calls == [str(tmp_path)]   # the second acquire re-read the directory
    transport._SharedContext.release(k1)
    transport._SharedContext.release(k2)


def test_a_client_whose_limit_is_below_a_publishers_messages_is_told(bus, monkeypatch, caplog):
    """Left by the nineteenth session: a client with a lower SOMV2V_MAX_MESSAGE_BYTES than a publisher's messages
    got none of them and said nothing (ZeroMQ drops the connection on each). Publishers now report their
    largest message, and the subscriber warns once a publisher and counts it (too_large)."""
    import logging
    src = Source(extra=True)      # ScattererMaps of ~78 kB on /links/A-B/density, while its states are heard
    anchor = Subscriber(["/links/A-B/channel"], "ChannelState")
    try:
        assert anchor.recv(10.0) is not None
        monkeypatch.setenv("SOMV2V_MAX_MESSAGE_BYTES", "20000")
        with caplog.at_level(logging.WARNING, logger="transport"):
            small = Subscriber(["/links/A-B/density"], "ScattererMap")
            try:
                end, got = time.monotonic() + 15, []
                while time.monotonic() < end and not small.node.subs["/links/A-B/density"].too_large:
                    r = small.recv(0.1)
                    if r is not None:
                        got.append(r)
                assert small.node.subs["/links/A-B/density"].too_large == 1
                assert got == []                  # what ZeroMQ does with them: nothing arrives
                for _ in range(20):                # told once, not every heartbeat
                    small.recv(0.05)
            finally:
                small.close()
        warned = [r for r in caplog.records if "SOMV2V_MAX_MESSAGE_BYTES" in r.getMessage()]
        assert len(warned) == 1 and "source sends messages of up to" in warned[0].getMessage()
        monkeypatch.delenv("SOMV2V_MAX_MESSAGE_BYTES")
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="transport"):
            ok = Subscriber(["/links/A-B/density"], "ScattererMap")
            try:
                assert ok.recv(10.0) is not None and ok.node.subs["/links/A-B/density"].too_large == 0
            finally:
                ok.close()
        assert not [r for r in caplog.records if "SOMV2V_MAX_MESSAGE_BYTES" in r.getMessage()]
    finally:
        anchor.close()
        src.close()


@pytest.mark.parametrize("make", [lambda: (t for t in ["/links/A-B/channel"]), lambda: ("/links/A-B/channel",),
                                  lambda: ["links/A-B/channel"]], ids=["generator", "tuple", "relative"])
def test_any_iterable_of_names_and_a_relative_name_subscribe(bus, make):
    """A client probe (21st session): Subscriber(<generator>) was used up by its own type check, subscribed to
    nothing and said it was connected; a relative name (no leading /) never connected, silently. A relative name
    is in the root namespace, as in ROS 2."""
    src = Source()
    try:
        with Subscriber(make(), "ChannelState") as sub:
            assert sub.topics == ["/links/A-B/channel"]
            assert sub.wait_connected(10) and sub.recv(5) is not None
    finally:
        src.close()


def test_no_topics_and_a_timeout_that_is_not_a_number_are_refused_by_name(bus):
    with pytest.raises(ValueError, match="at least one topic"):
        Subscriber([])
    with pytest.raises(TypeError, match="list of topic names"):
        Subscriber(5)
    with Subscriber(["/links/A-B/channel"]) as sub:
        with pytest.raises(TypeError, match="timeout_s should be seconds"):
            sub.recv("1")


def test_a_numpy_timeout_is_a_number(bus):
    """Review: the timeout check took only int and float, so recv(np.float32(0.05)) became a TypeError."""
    import numpy as np
    with Subscriber(["/links/A-B/channel"]) as sub:
        assert sub.recv(np.float32(0.05)) is None and sub.recv(np.int64(0)) is None


def test_a_node_without_a_master_says_so_once(caplog, monkeypatch):
    """A bag probe: `bag record` and `bag play` without a master ran on in silence and reported success."""
    import logging

    from runtime.graph import free_port
    node = transport.Node("lonely", master_uri=f"tcp://127.0.0.1:{free_port()}")
    try:
        with caplog.at_level(logging.WARNING, logger="transport"):
            end = time.monotonic() + 3 * transport.HEARTBEAT_S + 1.5
            while time.monotonic() < end:
                node.spin_once(0.05)
    finally:
        node.close()
    said = [r for r in caplog.records if "no master answers" in r.getMessage()]
    assert len(said) == 1, [r.getMessage() for r in caplog.records]


def test_a_node_busy_before_its_first_poll_is_not_told_there_is_no_master(bus, caplog, monkeypatch):
    """A README probe (22nd session): scar makes its Node, then loads and compiles for up to 18 s; its first
    heartbeat then found 3 s gone since the Node was made and said "no master answers" with the master up."""
    import logging
    monkeypatch.setattr(transport, "HEARTBEAT_S", 0.3)
    node = transport.Node("slow_starter")
    try:
        time.sleep(1.5)            # > 3 heartbeat periods of work before the first poll
        with caplog.at_level(logging.WARNING, logger="transport"):
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                node.spin_once(0.05)
        assert node.master_seen
    finally:
        node.close()
    assert not [r for r in caplog.records if "no master answers" in r.getMessage()]


def test_a_node_says_once_when_its_master_goes_and_when_it_is_back(caplog, monkeypatch):
    """A fault probe (22nd session): the launch that had started the master ended; the other launch's nodes went on
    in silence and its respawned scar was cut off without a word."""
    import logging
    import threading

    from runtime import master
    from runtime.graph import free_port
    monkeypatch.setattr(transport, "MASTER_LOST_S", 1.0)
    uri = f"tcp://127.0.0.1:{free_port()}"

    def start():
        stop = threading.Event()
        th = threading.Thread(target=master.serve, kwargs={"uri": uri, "should_stop": stop.is_set}, daemon=True)
        th.start()
        return stop, th
    stop, th = start()
    node = transport.Node("survivor", master_uri=uri)
    try:
        with caplog.at_level(logging.INFO, logger="transport"):
            end = time.monotonic() + 5
            while not node.master_seen:
                node.spin_once(0.05)
                assert time.monotonic() < end
            stop.set()
            th.join(5)
            end = time.monotonic() + 3
            while time.monotonic() < end:
                node.spin_once(0.05)
            lost = [r for r in caplog.records if "has not answered" in r.getMessage()]
            assert len(lost) == 1, [r.getMessage() for r in caplog.records]
            stop, th = start()
            end = time.monotonic() + 5
            while not [r for r in caplog.records if "answers again" in r.getMessage()]:
                node.spin_once(0.05)
                assert time.monotonic() < end
    finally:
        node.close()
        stop.set()
        th.join(5)


def test_a_node_busy_for_a_while_is_not_told_its_master_has_gone(bus, caplog, monkeypatch):
    """Review (22nd session): the heartbeat looked at the time since the last reply before reading the replies
    that came while the node was busy, so any long frame said "the master has not answered"."""
    import logging
    monkeypatch.setattr(transport, "MASTER_LOST_S", 1.0)
    node = transport.Node("busy")
    try:
        end = time.monotonic() + 5
        while not node.master_seen:
            node.spin_once(0.05)
            assert time.monotonic() < end
        with caplog.at_level(logging.WARNING, logger="transport"):
            node._next_heartbeat = 0
            node.spin_once(0.05)
            time.sleep(0.3)        # its reply arrives while the node is busy ...
            time.sleep(1.5)        # ... which lasts past MASTER_LOST_S
            for _ in range(5):
                node.spin_once(0.05)
    finally:
        node.close()
    assert not [r for r in caplog.records if "has not answered" in r.getMessage()]


def test_a_slow_reader_holds_a_bounded_queue_and_counts_what_it_drops(bus, monkeypatch):
    # a client probe, 23rd session: a reader sleeping per message fell behind without bound (139-s-old states,
    # 907 MB) and its stats said dropped 0
    from runtime import client
    monkeypatch.setattr(client, "MAX_QUEUED", 50, raising=False)
    src = Source()   # ~500 ChannelStates/s
    try:
        with Subscriber(["/links/A-B/channel"], "ChannelState") as sub:
            assert sub.wait_connected(10)
            seqs, most = [], 0
            end = time.monotonic() + 4
            while time.monotonic() < end:
                r = sub.recv(1)
                if r is not None:
                    seqs.append(r[1].header.seq)
                most = max(most, len(sub._queue))
                time.sleep(0.02)
            src.close()
            time.sleep(0.3)
            while (r := sub.recv(0.5)) is not None:   # what is still held, then nothing
                seqs.append(r[1].header.seq)
            st = sub.stats["/links/A-B/channel"]
        assert most <= 50                        # before: thousands
        gaps = sum(b - a - 1 for a, b in zip([-1] + seqs, seqs))
        # what ZeroMQ's high-water marks (about 1000 on each side) could not hold is lost, and counted: before,
        # `dropped` stayed 0 with thousands never read. (The Subscriber reads no more than it has room for, so
        # a lossless publisher is held back instead: test_a_lossless_publisher_into_a_slow_reader_loses_nothing)
        assert st["dropped"] == gaps
        assert st["read"] == len(seqs) and st["queued"] == 0
        assert st["read"] + st["dropped"] == seqs[-1] + 1   # every message published is read or counted
    finally:
        src.close()


def test_a_slow_reader_with_messages_held_stays_listed(bus):
    # heartbeats went out only when the queue was empty: a reader with a backlog vanished from `node list`
    # (master: timed out / registered / timed out; a client probe, 23rd session)
    import msgpack
    import zmq
    src = Source(period_s=0.004)
    try:
        with Subscriber(["/links/A-B/channel"], "ChannelState", name="slow_reader") as sub:
            assert sub.wait_connected(10)
            time.sleep(1)
            assert sub.recv(1) is not None and len(sub._queue) > 20   # a backlog
            end = time.monotonic() + 4.5                             # longer than the master's 3 s
            while time.monotonic() < end:
                assert sub.recv(1) is not None and sub._queue        # still held all along
                time.sleep(0.25)
            req = zmq.Context.instance().socket(zmq.REQ)
            req.setsockopt(zmq.LINGER, 0)
            req.connect(bus)
            req.send(msgpack.packb({"op": "list"}))
            assert req.poll(3000)
            names = [n["node"] for n in msgpack.unpackb(req.recv(), raw=False)["nodes"]]
            req.close()
            assert "slow_reader" in names                             # before: timed out
    finally:
        src.close()


def test_a_latest_subscription_holds_only_the_newest_message_of_each_topic(bus):
    # every drain's newest was queued behind the last one (here through wait_connected() in a loop, as a UI
    # checks its link): a latest reader read old ones (a client probe, 23rd session)
    src = Source(extra=True)
    try:
        with Subscriber(["/links/"], prefix=True, latest=True) as sub:
            end = time.monotonic() + 1
            while time.monotonic() < end:
                sub.wait_connected(1)
                assert len(sub._queue) <= 2               # one per topic; before: one per drain
            assert sub.stats["/links/"]["dropped"] > 0
            got = {sub.recv(1)[0], sub.recv(1)[0]}
            assert got == {"/links/A-B/channel", "/links/A-B/density"}
    finally:
        src.close()


def test_a_lossless_publisher_into_a_slow_reader_loses_nothing(bus):
    """Review (23rd session) of the bounded queue: `bag play -r 0` (XPUB_NODROP: publish waits when a queue is
    full) into a Subscriber reading a little slower: the node's whole drain (up to 10,000) was cut to MAX_QUEUED
    and 4,901 of 6,000 messages were dropped. Read no more than the queue has room for; the rest waits in
    ZeroMQ and holds the publisher back."""
    import threading

    import zmq
    n = 4000
    done = threading.Event()

    def play():
        node = transport.Node("play")
        pub = node.advertise("/links/Car1-Car2/channel", "ChannelState")
        node._pub_sock.setsockopt(zmq.XPUB_NODROP, 1)
        node._pub_sock.setsockopt(zmq.SNDTIMEO, 100)
        assert node.wait_for_subscribers(timeout_s=20)
        msg = examples.channel_state()
        for _ in range(n):
            while True:
                try:
                    pub.publish(msg, renumber=True)
                    break
                except zmq.Again:
                    node.spin_once(0)
            node.spin_once(0)
        end = time.monotonic() + 1
        while time.monotonic() < end:
            node.spin_once(0.05)
        done.set()
        node.close()
    with Subscriber(["/links/Car1-Car2/channel"], "ChannelState") as sub:
        th = threading.Thread(target=play)
        th.start()
        assert sub.wait_connected(10)
        got = 0
        while True:
            r = sub.recv(0.5)
            if r is None:
                if done.is_set():
                    break
                continue
            got += 1
            if got % 50 == 0:
                time.sleep(0.02)     # a little slower than the player
        th.join()
        st = sub.stats["/links/Car1-Car2/channel"]
    assert got == n and st["dropped"] == 0, (got, st)


def test_a_slow_reader_with_a_depth_reads_the_newest_and_counts_the_rest_at_once(bus):
    """Fault review (30th session): a reader sleeping per message read older and older states (39 s behind after
    40 s) with `dropped` 0, ZeroMQ holding the oldest ~1000 and dropping the newest. depth=N keeps the newest N of
    each subscription, as ROS 2's KEEP_LAST: what it reads stays fresh, and what it skips is counted as it goes.
    The default (every message in order, a lossless publisher held back) is unchanged."""
    src = Source(period_s=0.002)   # ~400 ChannelStates/s
    try:
        with Subscriber(["/links/A-B/channel"], "ChannelState", depth=5) as sub:
            assert sub.wait_connected(10)
            behind = []
            end = time.monotonic() + 2.5
            while time.monotonic() < end:
                r = sub.recv(1)
                assert r is not None and len(sub._queue) <= 5
                behind.append(src.sent - 1 - r[1].header.seq)      # how many newer ones were published already
                time.sleep(0.05)
            st = sub.stats["/links/A-B/channel"]
            assert st["dropped"] > 500                  # counted while reading, not minutes later
            # fresh all along: never more than the depth plus what a 50 ms nap lets through behind the newest
            assert max(behind[3:]) < 5 + 60, behind
    finally:
        src.close()
    with pytest.raises(ValueError, match="depth"):
        Subscriber(["/links/A-B/channel"], depth=0)
    with pytest.raises(ValueError, match="depth"):
        Subscriber(["/links/A-B/channel"], depth=True)


def test_a_slow_reader_with_a_depth_reads_every_subscription_in_turn(bus):
    """Client review (31st session): with depth=1 a slow reader of three links read one 66 times and the other two
    never; each drain re-queued the newest of each subscription in arrival order, so the topic published first in
    each frame was always at the head. Subscriptions are now read in turn, as a ROS 2 executor serves them."""
    src = Source(extra=True, period_s=0.002)   # a channel state, then a density map, each period
    try:
        for depth in (1, 2):
            with Subscriber(["/links/A-B/channel", "/links/A-B/density"], depth=depth) as sub:
                assert sub.wait_connected(10)
                got = collections.Counter()
                end = time.monotonic() + 1.5
                while time.monotonic() < end:
                    r = sub.recv(1)
                    assert r is not None
                    got[r[0]] += 1
                    time.sleep(0.03)
            assert min(got.values()) >= 0.4 * sum(got.values()) and len(got) == 2, (depth, got)
    finally:
        src.close()
