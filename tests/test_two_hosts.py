"""Two hosts in network namespaces with CURVE (issue 15): the graph split across them, a prefix
subscriber, and intruders (no CURVE; a key the directory does not list) that get nothing while the
graph keeps running. The namespaces are made by the test (tests/netns_two_hosts.py); skipped where
the machine does not allow user and network namespaces."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(240)
RATE_HZ = 10  # the source's rate in the driver


def _namespaces_allowed() -> str | None:
    for tool in ("unshare", "nsenter", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    r = subprocess.run(["unshare", "-rn", "ip", "link", "add", "t0", "type", "veth", "peer", "name", "t1"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        return f"user + network namespaces with veth are not allowed here: {r.stderr.strip()}"
    return None


def test_two_hosts_with_curve_refuse_keyless_and_unknown_peers():
    why = _namespaces_allowed()
    if why:
        pytest.skip(why)
    r = subprocess.run(["unshare", "-rn", sys.executable, str(ROOT / "tests" / "netns_two_hosts.py")],
                       capture_output=True, text=True, timeout=200, cwd=ROOT)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    # lidar on host A -> relay on host B -> prefix subscriber on host A, all over CURVE
    assert out["lidar_endpoint"].startswith("tcp://10.15.0.1:")
    assert out["prefix_before"] >= RATE_HZ * 3 // 2, out      # at least half the rate over 3 s
    assert out["prefix_during"] >= RATE_HZ * 3.5 // 2, out    # and while the intruders try
    for who in ("keyless", "wrong_key"):
        assert out[who] == {"node_messages": 0, "raw_messages": 0, "master_answered": False}, out
    assert out["nodes"] == ["prefix_sub", "relay", "synthetic_lidar"]
