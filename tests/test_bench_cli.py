"""`somv2v bench` end to end on a bag longer than --seconds: it plays and counts those seconds only
(a bag kept from a longer run was replayed whole: "4500/900 ChannelStates, -3600 lost", and the CPU
per frame divided by the shorter count)."""
import json
import subprocess
import sys

from tests.host_speed import REFERENCE_GFLOPS, host_gflops, is_slow


def test_bench_on_a_longer_bag_counts_and_plays_the_seconds_asked_for(tmp_path):
    bag, out = tmp_path / "long.mcap", tmp_path / "b.json"
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "sim", str(bag), "--seconds", "3"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bench", "--links", "1", "--seconds", "1", "--bag", str(bag),
                        "--no-floors", "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    row, = json.loads(out.read_text())   # one row per link count
    # what this test is about: the bench plays the 1 s asked for (10 frames) and its counts add up. A frame
    # conflated while scar is still warming up on a loaded machine (one of ten, once in a CI run of the
    # nineteenth session; two of ten in the twenty-second's, with a review running beside CI) is the benchmark's
    # finding, not a counting error: the counts must add up, and most frames arrive. On a host slower than the
    # reference (tests/host_speed.py) the bench still plays at 1x, as it must, and a cold scar serves its first
    # frames on numpy while its kernels load (somv2v/jit.py): five of ten were lost at 41 GFLOP/s in the
    # twenty-seventh session's CI. There the counts must add up and some frames arrive.
    most_lost = 9 if is_slow() else 3
    host = f"host {host_gflops():.0f} GFLOP/s (reference {REFERENCE_GFLOPS:.0f})"
    assert row["expected"] == 10 and row["received"] + row["lost"] == 10 and row["lost"] <= most_lost, (row, host)
