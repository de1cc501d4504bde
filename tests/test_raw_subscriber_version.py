"""Review (runtime/raw_subscriber_example.py against msgs/README.md): `_v` is an int, 1, and "a decoder must
reject any other value" (the reference decoder refuses true and 1.0). The example, which docs/streaming.md
offers as what a program in another language does, checks `m.get("_v") != 1`: Python's True == 1 and
1.0 == 1, so a message of `_v: true` (or 1.0) is taken as version 1."""
import json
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

ROOT = Path(__file__).resolve().parents[1]
TOPIC = "/links/Car1-Car2/channel"


@pytest.mark.parametrize("bad_version", [True, 1.0])
def test_raw_subscriber_example_skips_a_message_of_another_version(bad_version):
    ctx = zmq.Context()
    pub = ctx.socket(zmq.XPUB)
    pub.bind("tcp://127.0.0.1:0")
    endpoint = pub.getsockopt_string(zmq.LAST_ENDPOINT)
    master = ctx.socket(zmq.REP)     # a stand-in master: answers {"op": "list"} with the one publisher
    master.bind("tcp://127.0.0.1:0")
    uri = master.getsockopt_string(zmq.LAST_ENDPOINT)
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            if master.poll(50):
                master.recv()
                master.send(msgpack.packb({"ok": True, "nodes": [
                    {"node": "fake", "endpoint": endpoint, "pubs": {TOPIC: {"type": "ChannelState", "sent": 0}}}]}))
    th = threading.Thread(target=serve, daemon=True)
    th.start()
    proc = subprocess.Popen([sys.executable, str(ROOT / "runtime" / "raw_subscriber_example.py"), TOPIC, "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, SOMV2V_MASTER_URI=uri))
    try:
        assert proc.stdout.readline().strip() == "ready"
        assert pub.poll(10_000) and pub.recv()[:1] == b"\x01"      # the example has subscribed
        bad = msgpack.unpackb(msgs.encode(examples.channel_state(seq=1)))
        bad["_v"] = bad_version
        with pytest.raises(msgs.MessageError):                      # what the spec asks of a decoder
            msgs.decode(msgpack.packb(bad, use_bin_type=True))
        pub.send_multipart([TOPIC.encode(), msgpack.packb(bad, use_bin_type=True)])
        time.sleep(0.2)
        pub.send_multipart([TOPIC.encode(), msgs.encode(examples.channel_state(seq=2))])
        line = json.loads(proc.stdout.readline())
        proc.wait(10)
        # seq 1 (the _v: true one) is printed instead of skipped
        assert line["stamp_ns"] == 2 * 100_000_000, f"the example took a message of _v={bad_version!r} as version 1"
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
        stop.set()
        th.join(5)
        ctx.destroy(0)
