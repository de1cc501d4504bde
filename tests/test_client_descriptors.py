"""Many Subscribers in one process (review, eighteenth session): each Node had its own ZeroMQ context, ~7 file
descriptors, and at ~145 Subscribers under the default `ulimit -n 1024` libzmq aborted the whole process
(`Too many open files (src/epoll.cpp:38)`). Now the Nodes of a process share one context: 2 descriptors a
Subscriber, all of them given back on close, and running out is a ConfigError the program can catch."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from runtime.graph import free_port

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(120)

CHILD = textwrap.dedent("""
    import os, resource, sys
    resource.setrlimit(resource.RLIMIT_NOFILE, (1024, 1024))   # the usual default soft limit
    from runtime import config
    from runtime.client import Subscriber
    uri = sys.argv[1]
    base = len(os.listdir("/proc/self/fd"))
    subs = [Subscriber([f"/links/L{i}/channel"], "ChannelState", master_uri=uri) for i in range(200)]
    used = len(os.listdir("/proc/self/fd")) - base
    for s in subs:
        s.close()
    after = len(os.listdir("/proc/self/fd")) - base
    more = []
    try:
        for i in range(2000):
            more.append(Subscriber([f"/t{i}"], master_uri=uri))
        print("never ran out")
    except config.ConfigError as e:
        print("ran out after", len(more), ":", e)
    for s in more:
        s.close()
    print("used", used, "after", after, "final", len(os.listdir("/proc/self/fd")) - base)
""")


def test_hundreds_of_subscribers_share_one_context_and_running_out_is_an_error():
    r = subprocess.run([sys.executable, "-c", CHILD, f"tcp://127.0.0.1:{free_port()}"], capture_output=True,
                       text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=100)
    assert r.returncode == 0, r.stderr[-2000:]   # before: killed by SIGABRT at ~145 Subscribers
    lines = r.stdout.split("\n")
    used, after, final = (int(x) for x in lines[-2].split()[1::2])
    assert used <= 3 * 200, r.stdout      # 7 a Subscriber before (one context each)
    assert after <= 2 and final <= 2, r.stdout   # closing gives every descriptor back (the context's too)
    assert lines[0].startswith("ran out after") and "too many open files" in lines[0] and "ulimit" in lines[0]


CONNECT_CHILD = textwrap.dedent("""
    import resource, sys, time
    resource.setrlimit(resource.RLIMIT_NOFILE, (160, 160))
    from runtime.client import Subscriber
    uri = sys.argv[1]
    subs = []
    try:
        for i in range(60):
            subs.append(Subscriber(["/links/A-B/channel"], "ChannelState", master_uri=uri))
    except Exception as e:   # a ConfigError at socket creation is fine too: it is not silent
        print("refused at", len(subs), type(e).__name__)
    end = time.monotonic() + 8
    got = [0] * len(subs)
    while time.monotonic() < end and not all(g or s.node.counters.get("no_descriptors") for g, s in zip(got, subs)):
        for i, s in enumerate(subs):
            got[i] += s.recv(0) is not None
    silent = sum(1 for g, s in zip(got, subs) if not g and not s.node.counters.get("no_descriptors"))
    told = sum(1 for s in subs if s.node.counters.get("no_descriptors"))
    print("subs", len(subs), "receiving", sum(1 for g in got if g), "told", told, "silent", silent)
""")


def test_a_subscriber_that_cannot_connect_for_want_of_descriptors_says_so(bus):
    """Review, nineteenth session: the connections are opened by ZeroMQ's I/O thread, which only retries when
    it runs out of descriptors: under ulimit -n 256, 52 of 70 Subscribers looked connected and got nothing,
    with no word. Now each such connect is counted (no_descriptors) and logged instead. The master and the
    publisher live here; only the Subscribers' process is short of descriptors."""
    from tests.test_client_use import Source
    src = Source(period_s=0.01)
    try:
        r = subprocess.run([sys.executable, "-c", CONNECT_CHILD, bus], capture_output=True, text=True, cwd=ROOT,
                           env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=100)
    finally:
        src.close()
    assert r.returncode == 0, r.stderr[-2000:]
    last = r.stdout.split("\n")[-2].split()
    n, receiving, told, silent = (int(last[i]) for i in (1, 3, 5, 7))
    # every Subscriber either receives or was told (a ConfigError when made, no_descriptors when connecting)
    assert silent == 0 and receiving > 0 and (told > 0 or "refused at" in r.stdout), r.stdout
