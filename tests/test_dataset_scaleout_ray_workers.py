"""Review of the dataset build's scale-out: `--ray local --workers N` (or run_tasks(workers=N,
ray_address="local")) runs at most N shards at once, as the process pool does.

Found: the local Ray is started with ray.init() and no num_cpus, and each task asks for 1 CPU, so
--workers is ignored: a local Ray build runs one Sionna builder (~0.75 GB RSS each, measured
here) per CPU of the machine, however few workers were asked for, and nothing bounds its memory
(the tasks declare none). On this 2-CPU machine --workers 1 ran 2 at once.
somv2v/world/build_ray.py, run_tasks_on_ray (and run_tasks, which does not pass workers on)."""

import importlib.util
import os
import time

import numpy as np
import pytest


def fake_build_remote(cfg, task):   # pickled by reference: the Ray workers import this module
    t0 = time.time()
    time.sleep(1.5)
    return {"snapshot": np.int32(task.snapshot), "t0": np.float64(t0), "t1": np.float64(time.time()),
            "pid": np.int64(os.getpid())}


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs Ray (the `ray` extra)")
def test_ray_local_runs_at_most_workers_tasks_at_once(tmp_path, monkeypatch):
    import somv2v.world.build_ray as br
    from somv2v.world.dataset import BuildConfig, BuildTask, load_shard, run_tasks
    monkeypatch.setattr(br, "_build_remote", fake_build_remote)
    out = tmp_path / "low"
    out.mkdir()
    tasks = [BuildTask(str(tmp_path / "unused.yaml"), "low", s, str(out)) for s in range(1, 5)]
    run_tasks(tasks, BuildConfig(), len(tasks), workers=1, progress=False, ray_address="local")
    spans = sorted((float(z["t0"]), float(z["t1"])) for z in map(load_shard, sorted(out.glob("snap_*.npz"))))
    assert len(spans) == 4
    at_once = max(sum(a0 <= t < a1 for a0, a1 in spans) for t, _ in spans)
    assert at_once == 1, f"--workers 1 on a local Ray: {at_once} shards were built at once: {spans}"
