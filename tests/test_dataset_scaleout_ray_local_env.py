"""Review of the dataset build's scale-out: `dataset build --ray` (= `--ray local`) "starts a local
Ray" (README, docs/world/README.md), whatever the shell's environment says.

Found: run_tasks_on_ray calls ray.init() with no address for "local", and Ray then joins the
cluster named by RAY_ADDRESS (or the last `ray start` on this machine, /tmp/ray/ray_current_cluster)
instead of starting one -- without check_reachable and without shipping the code (no working_dir).
With RAY_ADDRESS=127.0.0.1:1 (nobody there) `--ray` waited on the GCS for the 120 s the review
gave it; with RAY_ADDRESS=http://127.0.0.1:8265 (what Ray's job-submission docs have users export)
it stopped with Ray's 4-line ValueError. ray.init(address="local") starts a new local Ray always.
somv2v/world/build_ray.py, run_tasks_on_ray."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios/reference/train/straight_s100.yaml"

DRIVER = '''
import sys
import numpy as np
import somv2v.world.build_ray as br

def fake(cfg, task):   # defined in __main__: Ray ships it by value
    return {"snapshot": np.int32(task.snapshot)}

br._build_remote = fake

if __name__ == "__main__":
    from runtime.cli import main
    sys.exit(main(["dataset", "build", "--scenario", sys.argv[1], "--vtd", "low", "--snapshots", "1:2",
                   "--split-block", "2", "--out", sys.argv[2], "--quiet", "--ray"]))
'''


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs Ray (the `ray` extra)")
def test_ray_local_starts_a_local_ray_even_with_RAY_ADDRESS_set(tmp_path):
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    out = tmp_path / "d"
    env = dict(os.environ, PYTHONPATH=str(ROOT), RAY_ADDRESS="127.0.0.1:1")
    try:
        r = subprocess.run([sys.executable, str(script), str(SCENARIO), str(out)], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=50)
    except subprocess.TimeoutExpired:
        pytest.fail("`dataset build --ray` with RAY_ADDRESS=127.0.0.1:1 in the environment still waits after 50 s "
                    "(it joins RAY_ADDRESS instead of starting a local Ray)")
    assert r.returncode == 0, r.stderr[-1500:]
    assert sorted(p.name for p in (out / "low").glob("snap_*.npz")) == ["snap_00001.npz", "snap_00002.npz"]
