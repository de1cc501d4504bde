"""Review (measurement commands): `somv2v bench --seconds 0.04` passes the CLI's "> 0" check, but the row's frame
count is round(0.04 * 10) = 0, so the replay gets duration 0 ("to the end of the bag") and run_bench divides the
CPU time by 0 frames: a ZeroDivisionError traceback after the whole graph ran (runtime/bench.py run_bench,
runtime/cli_bench.py _bench). Expected: one line refusing a --seconds under one frame (or a row that counts what
it played, with no negative lost)."""
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_bench_seconds_below_one_frame_is_one_line_not_a_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bench", "--links", "1", "--seconds", "0.04",
                        "--no-floors"], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
    out = r.stdout + r.stderr
    assert "Traceback" not in out and "ZeroDivisionError" not in out, out[-2000:]
    assert not re.search(r"-\d+ lost", out), out[-2000:]   # never a negative lost
