"""A ChannelState publisher at a steady rate in a thread, for the `topic hz` / `topic echo` tests."""
import contextlib
import threading
import time

from msgs import examples
from runtime.transport import Node


def _publish(topic: str, rate_hz: float, stop: threading.Event) -> None:
    node = Node("test_talker")
    pub = node.advertise(topic, "ChannelState")
    seq, nxt = 0, time.monotonic()
    try:
        while not stop.is_set():
            if time.monotonic() >= nxt:
                m = examples.channel_state("A-B", seq=seq)
                m.header.stamp_ns = m.header.pub_time_ns = time.time_ns()
                pub.publish(m)
                seq += 1
                nxt += 1.0 / rate_hz
            node.spin_once(max(0.0, min(0.005, nxt - time.monotonic())))
    finally:
        node.close()


@contextlib.contextmanager
def talker(topic: str, rate_hz: float):
    """Publishes on ``topic`` at ``rate_hz`` while the block runs (registered with the master before it starts)."""
    stop = threading.Event()
    th = threading.Thread(target=_publish, args=(topic, rate_hz, stop), daemon=True)
    th.start()
    # until the master lists the topic (a fixed 1.5 s could be short on a loaded machine, and the hz / echo
    # tests would then see "no publisher of" for it)
    from runtime.master import require_master
    end = time.monotonic() + 20
    while time.monotonic() < end and not any(topic in (n.get("pubs") or {}) for n in require_master()["nodes"]):
        time.sleep(0.1)
    time.sleep(0.3)   # and a few messages of it on the wire
    try:
        yield
    finally:
        stop.set()
        th.join(5)
