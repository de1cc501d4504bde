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
