"""Bus fuzz (issue 15): 10,000 hostile frames (nested, huge, out of range, ...) into a subscriber process.

It must not crash, must deliver exactly the valid messages, count every other one as
malformed, and decode each message in bounded memory. benchmarks/bus_fuzz.py reports the
decode time and memory per message kind.
"""
import json
import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest
import zmq

import msgs
from msgs import examples
from msgs.fuzz import TOPIC, corpus
from runtime import master
from runtime.graph import free_port
from tests.master_wait import wait_for_master

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(300)
N = 10000
SENTINEL_SEQ = 1 << 40

SUBSCRIBER = r"""
import json, sys
from runtime import transport
n = transport.Node("fuzzed")
n.subscribe("/links/A-B/channel", "ChannelState")
n.subscribe("/links/", None, prefix=True)
delivered = 0
while True:
    for topic, msg, _ in n.poll(0.1):
        if msg.header.seq == %d:
            st = n.subs["/links/A-B/channel"]
            print(json.dumps({"received": st.received, "malformed": st.malformed, "delivered": delivered}), flush=True)
            sys.exit(0)
        delivered += 1
""" % SENTINEL_SEQ


def test_decode_memory_is_bounded_per_message_and_answers_are_right():
    worst = {}
    for kind, frames, valid in corpus(N):
        if len(frames) != 2:
            continue
        payload = frames[1]
        tracemalloc.start()
        try:
            msgs.decode(payload)
            ok = True
        except msgs.MessageError:
            ok = False
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        if valid is not None:
            assert ok == valid, kind
        # msgpack copies a bin once (a valid message's arrays are views of that copy); beyond that, a small constant
        assert peak <= len(payload) + (2 << 20), f"{kind}: {peak} bytes to decode {len(payload)}"
        worst[kind] = max(worst.get(kind, 0), peak)
    print("peak decode memory per kind (bytes):", worst)


def test_ten_thousand_hostile_frames_do_not_crash_a_subscriber(monkeypatch):
    uri = f"tcp://127.0.0.1:{free_port()}"
    env = dict(os.environ, SOMV2V_MASTER_URI=uri, PYTHONPATH=str(ROOT))
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    m = subprocess.Popen([sys.executable, "-m", "runtime.runner", "master", f"uri:={uri}"], env=env)
    ctx = zmq.Context()
    raw = ctx.socket(zmq.XPUB)
    raw.setsockopt(zmq.LINGER, 0)
    raw.setsockopt(zmq.SNDHWM, 0)  # no loss on our side: the subscriber must see every frame
    raw.bind("tcp://127.0.0.1:0")
    ep = raw.getsockopt_string(zmq.LAST_ENDPOINT)
    sub = None
    try:
        wait_for_master(uri)
        hb = {"op": "heartbeat", "id": "fuzzer-1", "node": "fuzzer", "pid": os.getpid(), "endpoint": ep,
              "pubs": {TOPIC.decode(): {"type": "ChannelState"}}, "subs": {}}
        assert master.request(hb, uri)["ok"]
        sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER], env=env, stdout=subprocess.PIPE, text=True)
        joined = 0
        end = time.monotonic() + 30
        while joined < 2:  # the exact and the prefix subscription
            assert time.monotonic() < end, "the subscriber never subscribed"
            master.request(hb, uri)
            if raw.poll(200):
                joined += raw.recv()[0] == 1
        sent = valid = maybe = 0
        for kind, frames, ok in corpus(N):
            raw.send_multipart(frames)
            sent += 1
            valid += ok is True
            maybe += ok is None
            if sent % 1000 == 0:
                master.request(hb, uri)
                assert sub.poll() is None, f"subscriber died with {sub.returncode} after {sent} frames"
        sentinel = examples.channel_state("A-B")
        sentinel.header.seq = SENTINEL_SEQ
        raw.send_multipart([TOPIC, msgs.encode(sentinel)])
        out, _ = sub.communicate(timeout=240)
        assert sub.returncode == 0, f"subscriber died with {sub.returncode}"
        counts = json.loads(out.strip().splitlines()[-1])
        assert counts["received"] == N + 1
        assert valid <= counts["delivered"] <= valid + maybe
        assert counts["delivered"] + counts["malformed"] == N
        print(f"fuzz: {N} frames, {counts['delivered']} valid delivered, {counts['malformed']} malformed, 0 crashes")
    finally:
        if sub is not None and sub.poll() is None:
            sub.kill()
        m.terminate()
        m.wait(5)
        ctx.destroy(0)
