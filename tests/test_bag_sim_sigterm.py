"""Review (bag faults): `somv2v bag sim` writes into a hidden temporary `.<name>.<random>.part` beside the output
and renames it when complete. Ctrl-C (SIGINT) removes it and says "OUTPUT not written", but SIGTERM (`timeout`,
`kill`, a CI job's stop) ends the process with the default action: the hidden .part file (65 MB after 3 s of a
10 s run) stays behind, unnamed, and every stopped run leaves another. SIGTERM should stop it as Ctrl-C does
(the nodes and `bag record` treat SIGTERM as Ctrl-C)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parent.parent


def test_a_sigtermed_bag_sim_leaves_no_hidden_partial_file(tmp_path):
    out = tmp_path / "sim.mcap"
    p = subprocess.Popen([sys.executable, "-m", "runtime.cli", "bag", "sim", str(out), "--seconds", "20"],
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    end = time.monotonic() + 30
    while time.monotonic() < end and not any(tmp_path.glob(".*.part")):   # it has started writing
        time.sleep(0.1)
    assert any(tmp_path.glob(".*.part")), "bag sim never started writing"
    time.sleep(0.5)
    p.send_signal(signal.SIGTERM)
    err = p.communicate(timeout=30)[1]
    left = sorted(x.name for x in tmp_path.iterdir())
    assert not out.exists()
    assert left == [], f"rc {p.returncode}, left behind: {left}; stderr tail: {err[-200:]!r}"
