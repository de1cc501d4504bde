"""Review of the dataset build's scale-out: a Ray build task that raises stops the build with one
line that says what went wrong, as the process pool's line does.

Found: the line is "a Ray build task failed on broken.yaml low snapshot 2: RayTaskError(ScenarioError):
\\x1b[36mray::_build_remote()\\x1b[39m (pid=2141, ip=192.0.2.2)" -- the first line of a RayTaskError
is Ray's colour-coded task header, so the cause ("not valid YAML (line 2 ...)", or whatever the
ray tracer said) is cut off, and terminal escape codes are printed.
somv2v/world/build_ray.py, run_tasks_on_ray: str(e).splitlines()[0] of the RayTaskError
instead of its cause."""

import importlib.util

import pytest

from somv2v.errors import SomError


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs Ray (the `ray` extra)")
def test_ray_task_failure_line_gives_the_cause(tmp_path):
    from somv2v.world.dataset import BuildConfig, BuildTask, run_tasks
    broken = tmp_path / "broken.yaml"
    broken.write_text("snapshots: [1\n")  # not valid YAML: the worker's load_scenario raises
    out = tmp_path / "low"
    out.mkdir()
    with pytest.raises(SomError) as ei:
        run_tasks([BuildTask(str(broken), "low", 2, str(out))], BuildConfig(), 1, progress=False,
                  ray_address="local")
    msg = str(ei.value)
    assert "snapshot 2" in msg and "\n" not in msg
    assert "not valid YAML" in msg, f"the cause is cut off: {msg!r}"
    assert "\x1b" not in msg, f"terminal escape codes in the line: {msg!r}"
