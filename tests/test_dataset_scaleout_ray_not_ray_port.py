"""Review of the dataset build's scale-out: `--ray HOST:PORT` where something answers that is not
a Ray cluster (the dashboard's port 8265 given for the GCS port 6379, any other service) must
fail fast in one line, as an address nobody answers does.

Found: check_reachable only opens a TCP connection, which succeeds; then ray.init(address=...)
retries the GCS without end ("Failed to connect to GCS ... within 5 seconds", "Timed out while
waiting for GCS" every ~40 s): the build hung for the 500 s the review waited.
somv2v/world/build_ray.py: check_reachable / run_tasks_on_ray (no bound on ray.init)."""

import http.server
import importlib.util
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios/reference/train/straight_s100.yaml"


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs Ray (the `ray` extra)")
def test_ray_address_of_a_service_that_is_not_ray_fails_fast_in_one_line(tmp_path):
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        cmd = [sys.executable, "-m", "runtime.cli", "dataset", "build", "--scenario", str(SCENARIO), "--vtd", "low",
               "--snapshots", "1:1", "--split-block", "2", "--out", str(tmp_path / "d"), "--quiet",
               "--ray", f"127.0.0.1:{srv.server_address[1]}"]
        try:
            r = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                               text=True, timeout=45)
        except subprocess.TimeoutExpired:
            pytest.fail("`dataset build --ray HOST:PORT` of a port that is not Ray still waits after 45 s")
    finally:
        srv.shutdown()
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "somv2v dataset: --ray 127.0.0.1" in r.stderr
