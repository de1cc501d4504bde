"""Review of the dataset build's scale-out: stopping the driver of a process-pool build
(SIGTERM from `timeout`, a CI job's stop or `kill`; SIGKILL) must stop the build's workers.

Found: `somv2v dataset build --workers 2` killed with SIGTERM (or -9) exits, but its two spawned
workers are re-parented to init and go on ray-tracing the whole remaining queue, writing shards
into --out for as long as the build would have taken (a 37-minute build: 37 minutes of two
cores, and racing a rerun into the same --out, whose prepare_vtd_dir deletes their *.tmp files).
The Ray path does not have this (its workers die with the driver).
somv2v/world/dataset.py run_tasks / _pool_worker: the workers neither die with their parent
(no SIGTERM handling in `dataset build`, no parent-death check in _pool_worker), only on
KeyboardInterrupt."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios/reference/train/straight_s100.yaml"

# The real CLI, with each snapshot's build replaced by a 0.3 s sleep: the spawned workers run this
# file as __mp_main__, so they get the stand-in too.
DRIVER = '''
import sys, time
import numpy as np
import somv2v.world.dataset as ds

def slow(cache, task):
    time.sleep(0.3)
    return {"snapshot": np.int32(task.snapshot)}

ds.build_task = slow

if __name__ == "__main__":
    from runtime.cli import main
    sys.exit(main(["dataset", "build", "--scenario", sys.argv[1], "--vtd", "low", "--snapshots", "1:80",
                   "--split-block", "2", "--out", sys.argv[2], "--workers", "2", "--quiet"]))
'''


def _children(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, ValueError, IndexError):
                pass
    return out


def _alive(pid):
    try:
        st = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
        return st != "Z"
    except OSError:
        return False


def _stop_driver(tmp_path, sig):
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    out = tmp_path / "data"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, str(script), str(SCENARIO), str(out)], cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = []
    try:
        deadline = time.time() + 40
        while len(list((out / "low").glob("snap_*.npz"))) < 2:
            assert p.poll() is None and time.time() < deadline, "the build did not start"
            time.sleep(0.1)
        workers = [c for c in _children(p.pid)
                   if b"spawn_main" in (Path("/proc") / str(c) / "cmdline").read_bytes()]  # not the resource tracker
        assert workers, "no pool workers found"
        p.send_signal(sig)
        p.wait(timeout=20)
        time.sleep(0.5)
        n_then = len(list((out / "low").glob("snap_*.npz")))
        time.sleep(3)
        n_later = len(list((out / "low").glob("snap_*.npz")))
        left = [w for w in workers if _alive(w)]
        return n_then, n_later, left
    finally:
        if p.poll() is None:
            p.kill()
        for w in workers:   # the orphans this test made
            if _alive(w):
                os.kill(w, signal.SIGKILL)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_stopping_the_pool_driver_stops_its_workers(tmp_path, sig):
    n_then, n_later, left = _stop_driver(tmp_path, sig)
    assert not left and n_later == n_then, (
        f"after the driver was stopped ({sig.name}), {len(left)} pool worker(s) still ran and wrote "
        f"{n_later - n_then} more shards in 3 s")
