"""Review (bag faults): `bag play` of a bag with malformed messages skips them (right) but

1. never counts them anywhere a user sees: nodes/replay.messages keeps a local `bad` that only gates the
   first three warnings; the last line says "published 30 messages in 1 loop(s)" of a bag of 40 with 10
   malformed, and the replay node has no counter for `somv2v topic list` (the recorder says "(N skipped)");
2. with --loop, `bad` starts again at 0 each pass, so the three warnings are repeated every loop: at -r 1000
   a 2 s bag logged ~4000 warning lines in 3 s, not "at bounded cost" (README, "The streaming system").
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import msgs
from msgs import examples
from runtime.bag import BagWriter
from runtime.graph import free_port

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parent.parent


def _bag(path):
    """40 messages on two topics, 10 of them malformed (5 not msgpack, 5 cut short)."""
    with BagWriter(path) as w:
        for seq in range(20):
            for v in ("Car1", "Car2"):
                m = examples.lidar_scan(v, seq=seq, n_points=50, stamp_ns=10**18 + seq * 100_000_000)
                data = msgs.encode(m)
                if v == "Car1" and seq % 4 == 1:
                    data = b"\xc1garbage"
                elif v == "Car1" and seq % 4 == 2:
                    data = data[:-7]
                w.write(f"/{v}/lidar", "LidarScan", data, m.header.stamp_ns, m.header.stamp_ns, seq)
    return path


def _env():
    # no master needed: the replay publishes to nobody, which is enough to see what it says
    return dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")


def test_play_reports_how_many_malformed_messages_it_skipped(tmp_path):
    bag = _bag(tmp_path / "bad.mcap")
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "play", str(bag), "-r", "1000"],
                       capture_output=True, text=True, cwd=ROOT, timeout=40, env=_env())
    assert r.returncode == 0, r.stderr
    out = r.stdout + r.stderr
    assert "published 30 messages" in out, out
    assert re.search(r"\b10\b[^\n]*(malformed|skipped)|(malformed|skipped)[^\n]*\b10\b", out), (
        "the 10 malformed messages skipped are counted nowhere:\n" + out)


def test_play_loop_does_not_repeat_the_malformed_warnings_every_pass(tmp_path):
    bag = _bag(tmp_path / "bad.mcap")
    p = subprocess.Popen([sys.executable, "-m", "runtime.cli", "bag", "play", str(bag), "-r", "1000", "--loop"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=_env())
    time.sleep(4)
    p.send_signal(signal.SIGINT)
    out = p.communicate(timeout=20)[0]
    loops = re.search(r"in (\d+) loop", out)
    warnings = out.count("skipping a malformed message")
    assert loops and int(loops.group(1)) > 10, out[-500:]
    assert warnings <= 20, f"{warnings} warning lines in {loops.group(1)} loops"
