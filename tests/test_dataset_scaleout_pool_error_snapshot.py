"""Review of the dataset build's scale-out: a pool worker whose snapshot raises stops the build
with one line that names that snapshot (the Ray path does: "... snapshot N: ..."), and the
shards built before it stay.

Found: the pool's line is "a build worker failed: RuntimeError: boom" -- which of the
(possibly thousands of) snapshots, scenes and VTDs failed is not said
(somv2v/world/dataset.py, _pool_worker / run_tasks)."""

import multiprocessing
import re

import numpy as np
import pytest

from somv2v.errors import SomError


def test_pool_worker_failure_names_the_snapshot(tmp_path, monkeypatch):
    import somv2v.world.dataset as ds

    def fake_build(cache, task):   # the forked worker inherits this
        if task.snapshot == 3:
            raise RuntimeError("boom")
        return {"snapshot": np.int32(task.snapshot)}

    monkeypatch.setattr(ds, "build_task", fake_build)
    real = multiprocessing.get_context
    monkeypatch.setattr(multiprocessing, "get_context", lambda method=None: real("fork"))
    out = tmp_path / "low"
    out.mkdir()
    tasks = [ds.BuildTask(str(tmp_path / "scene_a.yaml"), "low", s, str(out)) for s in range(1, 6)]
    with pytest.raises(SomError) as ei:
        ds.run_tasks(tasks, ds.BuildConfig(), len(tasks), workers=1, progress=False)
    msg = str(ei.value)
    assert "\n" not in msg and "boom" in msg
    assert sorted(p.name for p in out.glob("snap_*.npz")) == ["snap_00001.npz", "snap_00002.npz"]
    assert re.search(r"snapshot\D{0,3}3\b|snap_00003", msg), f"the failing snapshot is not named: {msg!r}"
