"""Review of the ops CLI: `topic hz --duration S` shorter than the window prints nothing.

`--duration` is "stop after S seconds"; the loop stops before the window's print, so `hz T --duration 0.6` (window 1)
exits 0 having printed no rate at all, and `--duration 3` prints two lines (the third second's messages are never
reported). Expected: the messages counted before the stop are reported (a last, partial window).
"""
import threading
import time

from msgs import examples
from runtime.cli import main as cli_main
from runtime.transport import Node

TOPIC = "/review/duration"


def _publisher(stop: threading.Event, rate_hz: float = 50.0):
    node = Node("review_duration")
    pub = node.advertise(TOPIC, "ChannelState")
    seq, nxt = 0, time.monotonic()
    try:
        while not stop.is_set():
            if time.monotonic() >= nxt:
                m = examples.channel_state("A-B", seq=seq)
                m.header.stamp_ns = m.header.pub_time_ns = time.time_ns()
                pub.publish(m)
                seq += 1
                nxt += 1.0 / rate_hz
            node.spin_once(0.005)
    finally:
        node.close()


def test_hz_with_a_duration_shorter_than_the_window_reports_a_rate(bus, capsys):
    stop = threading.Event()
    th = threading.Thread(target=_publisher, args=(stop,), daemon=True)
    th.start()
    time.sleep(1.5)
    try:
        assert cli_main(["topic", "hz", TOPIC, "--duration", "0.6"]) == 0
    finally:
        stop.set()
        th.join(5)
    out = capsys.readouterr().out
    assert f"{TOPIC}: " in out and " Hz" in out, repr(out)
