"""Review (bag faults): messages the bus drops before the recorder reads them (a recorder that stalls: a slow
disk, a paused process; ZeroMQ's high-water marks then drop the newest) leave holes in the bag that the
recorder counts (`dropped` in `somv2v topic list`, from the seq gaps) but never says: its last line is
"wrote N messages to BAG (0 skipped)", with no warning, so once it has exited nothing tells that the bag is
incomplete. Reproduced by hand: a recorder SIGSTOPped 30 s with 3 x 50 Hz scans lost 1565 of 5307 messages;
`topic list` said dropped 521/522/522, the recorder said "wrote 3742 messages ... (0 skipped)"."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import msgs
from runtime.bag import read_bag
from runtime.graph import free_port, stop_process
from tests.master_wait import wait_for_master

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parent.parent


def _spawn(node, *args, env):
    return subprocess.Popen([sys.executable, "-m", "runtime.runner", node, *args], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_a_recorder_whose_bag_has_holes_says_so(tmp_path):
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    procs = [_spawn("master", env=env)]
    try:
        wait_for_master(env["SOMV2V_MASTER_URI"], proc=procs[0])
        out = tmp_path / "rec.mcap"
        rec = _spawn("recorder", f"output:={out}", env=env)
        procs.append(rec)
        src = _spawn("synthetic_lidar", "vehicles:=[Car1,Car2,Car3]", "rate_hz:=1000", "n_points:=10",
                     "wait_subscribers:=true", env=env)
        procs.append(src)
        time.sleep(3)
        rec.send_signal(signal.SIGSTOP)   # a stalled recorder: the bus queues, then drops
        time.sleep(6)
        rec.send_signal(signal.SIGCONT)
        time.sleep(3)
        stop_process(src, 5)
        rec.send_signal(signal.SIGINT)
        log = rec.communicate(timeout=20)[0]
        holes = 0
        for topic in ("/Car1/lidar", "/Car2/lidar", "/Car3/lidar"):
            seqs = sorted(msgs.decode(m.payload).header.seq for m in read_bag(out, [topic]))
            holes += seqs[-1] - seqs[0] + 1 - len(set(seqs))
        assert holes > 0, "the stall lost nothing: no drop to report (make the stall longer)"
        text = log.replace(str(tmp_path), "TMP")   # the pytest path has words of its own
        said = re.search(r"\b(dropped|lost|missing)\b\D{0,40}\d+|\d+\D{0,40}\b(dropped|lost|missing)\b", text)
        assert said, f"{holes} messages missing from the bag, and the recorder's log says nothing:\n{log[-600:]}"
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGCONT)
                except ProcessLookupError:
                    pass
            stop_process(p, 5)
