"""Review of the ops CLI: `topic hz` on a steady 10 Hz stream.

`hz` prints messages-counted / seconds-since-the-last-print. Its windows end on a 0.1 s poll, not on a message, so a
window holds one message more or less than the rate gives: a steady 10 Hz publisher (and lidar_sim's /Car1/lidar,
checked live) shows 6.68, 13.31, 8.35, 11.98 Hz with `--window 0.25` and 10.98 / 10.64 Hz at the default window.
`ros2 topic hz` reports 1 / the mean interval between the messages of its window: 10.0.
"""
import re
import threading
import time

from msgs import examples
from runtime.cli import main as cli_main
from runtime.transport import Node

TOPIC = "/review/steady"


def _publisher(stop: threading.Event, rate_hz: float):
    node = Node("review_steady")
    pub = node.advertise(TOPIC, "ChannelState")
    seq, nxt = 0, time.monotonic()
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now >= nxt:
                m = examples.channel_state("A-B", seq=seq)
                m.header.stamp_ns = m.header.pub_time_ns = time.time_ns()
                pub.publish(m)
                seq += 1
                nxt += 1.0 / rate_hz
            node.spin_once(max(0.0, min(0.005, nxt - time.monotonic())))
    finally:
        node.close()


def test_hz_of_a_steady_10hz_stream_says_10hz_in_short_windows(bus, capsys):
    stop = threading.Event()
    th = threading.Thread(target=_publisher, args=(stop, 10.0), daemon=True)
    th.start()
    time.sleep(1.5)
    try:
        assert cli_main(["topic", "hz", TOPIC, "--window", "0.25", "--duration", "4"]) == 0
    finally:
        stop.set()
        th.join(5)
    out = capsys.readouterr().out
    rates = [float(x) for x in re.findall(r": ([0-9.]+) Hz", out)]
    steady = rates[2:]   # the first windows: while the subscription connects
    assert len(steady) >= 5, out
    assert all(8.5 <= r <= 11.5 for r in steady), out
