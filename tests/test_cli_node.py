"""`somv2v node list / info` and `topic info`, the introspection a ROS 2 user reaches for first (a client probe,
21st session: neither existed)."""
from msgs import examples
from runtime.cli import main as cli_main
from runtime.transport import Node
from tests.test_bad_input_cli import one_line_error


def _spin(*nodes, n=10):
    for _ in range(n):
        for x in nodes:
            x.spin_once(0.02)


def test_node_list_info_and_topic_info_show_the_live_graph(bus, capsys):
    pub, sub = Node("talker"), Node("listener")
    p = pub.advertise("/links/A-B/channel", "ChannelState")
    sub.subscribe("/links/A-B/channel", "ChannelState")
    _spin(pub, sub)
    end = 0
    while not p.subscribers and end < 100:
        _spin(pub, sub, n=1)
        end += 1
    for seq in range(3):
        p.publish(examples.channel_state(seq=seq))
    import time
    end = time.monotonic() + 2.5   # the counters reach the master with each node's next heartbeat
    while time.monotonic() < end:
        _spin(pub, sub, n=1)
    try:
        assert cli_main(["node", "list"]) == 0
        out = capsys.readouterr().out
        assert "talker" in out and "listener" in out, out
        assert cli_main(["node", "info", "talker"]) == 0
        out = capsys.readouterr().out
        assert "/links/A-B/channel" in out and "type ChannelState" in out and "sent 3" in out, out
        assert cli_main(["topic", "info", "links/A-B/channel"]) == 0   # relative: the root namespace
        out = capsys.readouterr().out
        assert "type: ChannelState" in out and "publishers: 1" in out and "subscribers: 1" in out, out
        assert "talker" in out and "listener" in out and "received 3" in out, out
        one_line_error(capsys, ["node", "info", "nobody"], "no live node named 'nobody'", "talker")
        one_line_error(capsys, ["topic", "info", "/nothing"], "/nothing: no live node")
    finally:
        pub.close(), sub.close()


def test_node_list_without_a_master_is_one_line(capsys, monkeypatch):
    from runtime.graph import free_port
    monkeypatch.setenv("SOMV2V_MASTER_URI", f"tcp://127.0.0.1:{free_port()}")
    one_line_error(capsys, ["node", "list"], "no master answers")


def test_a_prefix_subscriber_is_listed_on_the_topics_it_covers(bus, capsys):
    # a client probe, 23rd session: a `/links/` subscriber was missing from `topic info` and from `topic list`'s
    # sub column of the topics it read (only `node info` showed it)
    from runtime import master
    from runtime.introspect import topics_table
    pub, sub, other = Node("talker"), Node("wide_listener"), Node("scan_listener")
    pub.advertise("/links/A-B/channel", "ChannelState")
    sub.subscribe("/links/", "ChannelState", prefix=True)
    other.subscribe("/Car1/", None, prefix=True)
    _spin(pub, sub, other)
    try:
        table = topics_table(master.request({"op": "list"}, bus)["nodes"])
        r = table["/links/A-B/channel"]
        assert r["subscribers"] == ["wide_listener"] and r["prefix_subscribers"] == {"wide_listener": "/links/"}
        assert cli_main(["topic", "list", "-v"]) == 0
        out = capsys.readouterr().out
        line = next(l for l in out.splitlines() if l.startswith("/links/A-B/channel"))
        assert line.split()[2:4] == ["1", "1"], out                  # pub 1, sub 1 (before: sub 0)
        assert "wide_listener (prefix '/links/')" in out, out
        assert cli_main(["topic", "info", "/links/A-B/channel"]) == 0
        out = capsys.readouterr().out
        assert "subscribers: 1" in out and "wide_listener" in out and "prefix '/links/'" in out, out
        assert "scan_listener" not in out, out                        # its prefix does not cover the topic
    finally:
        pub.close(), sub.close(), other.close()
