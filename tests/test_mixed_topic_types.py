"""A publisher of another type on a topic (a rogue or misconfigured node) no longer takes the topic over (a fault
probe, 21st session): the topic table gave the topic the type of whichever publisher the master listed last,
`topic list` said nothing, and the recorder, subscribed with that type, dropped every real message on it."""
import threading
import time

from msgs import examples
from runtime.introspect import topics_table

TOPIC = "/links/Car1-Car2/channel"


def test_the_topic_table_names_every_publisher_type_and_claims_none():
    nodes = [{"node": "channel_0", "pubs": {TOPIC: {"type": "ChannelState"}}},
             {"node": "rogue", "pubs": {TOPIC: {"type": "LidarScan"}}},
             {"node": "monitor", "subs": {TOPIC: {"type": "ChannelState"}}}]
    r = topics_table(nodes)[TOPIC]
    assert r["type"] is None and r["types"] == ["ChannelState", "LidarScan"]
    assert r["publisher_types"] == {"channel_0": "ChannelState", "rogue": "LidarScan"}
    assert topics_table(nodes[:1] + nodes[2:])[TOPIC]["type"] == "ChannelState"   # agreeing: that type


def test_the_recorder_keeps_the_real_messages_beside_a_rogue_types(bus, tmp_path, capsys):
    from nodes import recorder
    from runtime.bag import bag_info, iter_bag
    from runtime.cli import main as cli_main
    from runtime.transport import Node
    real, rogue = Node("channel_0"), Node("rogue")
    pubs = [real.advertise(TOPIC, "ChannelState"), rogue.advertise(TOPIC, "LidarScan")]
    for _ in range(10):           # the master hears of both publishers first
        real.spin_once(0.02), rogue.spin_once(0.02)
    assert cli_main(["topic", "list"]) == 0
    out = capsys.readouterr().out
    assert "ChannelState|LidarScan" in out and "has publishers of different types" in out, out
    stop = threading.Event()
    bag = tmp_path / "r.mcap"
    th = threading.Thread(target=recorder.main, args=({"output": str(bag), "topics": [TOPIC]}, {}, "rec", stop.is_set),
                          daemon=True)
    th.start()
    sent = 0
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and sent < 5:
            real.spin_once(0.05), rogue.spin_once(0.0)
            if all(p.subscribers for p in pubs):
                pubs[0].publish(examples.channel_state(seq=sent))
                pubs[1].publish(examples.lidar_scan(seq=sent, n_points=20))
                sent += 1
        time.sleep(0.5)
    finally:
        stop.set()
        th.join(10)
        real.close(), rogue.close()
    got = [(m.topic, m.type) for m in iter_bag(bag)]
    assert sent == 5
    assert got.count((TOPIC, "ChannelState")) == 5 and got.count((TOPIC, "LidarScan")) == 5, got
    bag_info(bag)   # a bag with two channels on one topic reads back


def test_a_bag_with_two_types_on_a_topic_reads_back_whole(tmp_path):
    """Review: bag info and the replay's topic table were keyed by topic, so the last channel hid the others
    (30 scans on /Car1/lidar listed as 1 ChannelState, and replayed as a ChannelState topic)."""
    from runtime.bag import BagWriter, bag_info, bag_topics
    bag = tmp_path / "two.mcap"
    with BagWriter(bag) as w:
        for seq in range(30):
            w.write_message("/Car1/lidar", examples.lidar_scan(seq=seq, n_points=10, stamp_ns=(seq + 1) * 10**8))
        w.write_message("/Car1/lidar", examples.channel_state(seq=0))
    info = bag_info(bag)["topics"]["/Car1/lidar"]
    assert info["count"] == 31 and info["types"] == {"somv2v/LidarScan": 30, "somv2v/ChannelState": 1}, info
    assert bag_topics(bag) == {"/Car1/lidar": "LidarScan"}


def test_export_and_recover_replace_an_existing_file_only_with_force(tmp_path, capsys):
    """A bag probe: `bag export BAG --foxglove OTHER.mcap` replaced OTHER (a somv2v bag given by mistake) silently."""
    from runtime.bag import BagWriter
    from runtime.cli import main as cli_main
    from tests.test_bad_input_cli import one_line_error
    src, other = tmp_path / "src.mcap", tmp_path / "other.mcap"
    for p in (src, other):
        with BagWriter(p) as w:
            w.write_message("/Car1/lidar", examples.lidar_scan(n_points=10))
    before = other.read_bytes()
    one_line_error(capsys, ["bag", "export", str(src), "--foxglove", str(other)], "exists; pass --force")
    one_line_error(capsys, ["bag", "recover", str(src), "-o", str(other)], "exists; pass --force")
    assert other.read_bytes() == before
    assert cli_main(["bag", "export", str(src), "--foxglove", str(other), "--force"]) == 0
    assert other.read_bytes() != before


def test_topic_list_warns_of_a_type_no_somv2v_node_can_read(bus, capsys):
    """A client probe (22nd session): a raw client's heartbeat with the type "Bogus" (a typo) was listed as is."""
    from runtime import master
    from runtime.cli import main as cli_main
    master.request({"op": "heartbeat", "id": "raw-x", "node": "raw", "pid": 0, "endpoint": "tcp://127.0.0.1:1",
                    "pubs": {"/weird/b": {"type": "LidarScna"}}, "subs": {}}, bus)
    assert cli_main(["topic", "list"]) == 0
    out = capsys.readouterr().out
    assert "/weird/b is published as LidarScna, not a somv2v message type" in out, out
