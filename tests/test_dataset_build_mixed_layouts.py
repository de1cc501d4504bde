"""Review (offline ML CLI): a multi-scene build into a single-scene dataset's --out, or a single-scene build into a
multi-scene root, is taken silently. README: "a rerun with other settings is refused"; here the earlier build's
data simply vanish from every reader (a root with scenes.json is read as multi-scene only; ROOT/<vtd>/ is ignored)."""
import pytest

from runtime.cli import main as cli_main
from somv2v.world.scenario import DEFAULT_SCENARIO
from tests.synthetic_datasets import write_multi_scene, write_single_scene


def _no_build(monkeypatch):
    import somv2v.world.dataset as D
    monkeypatch.setattr(D, "run_tasks", lambda *a, **k: None)   # no ray tracing: only the refusal matters


def _refused(capsys, monkeypatch, root, *build) -> bool:
    """`dataset build ... --out root` stops with rc 2 and no traceback."""
    _no_build(monkeypatch)
    rc = cli_main(["dataset", "build", *build, "--vtd", "low", "--out", str(root), "--quiet"])
    err = capsys.readouterr().err
    return rc == 2 and "Traceback" not in err


def test_multi_scene_build_into_a_single_scene_dataset_is_refused(capsys, monkeypatch, tmp_path):
    root = write_single_scene(tmp_path / "ds")
    assert _refused(capsys, monkeypatch, root, "--scenarios", str(DEFAULT_SCENARIO), "--every", "1500"), \
        "a multi-scene build was started over a single-scene dataset"
    assert not (root / "scenes.json").exists()   # the single-scene dataset stays readable


def test_single_scene_build_into_a_multi_scene_dataset_is_refused(capsys, monkeypatch, tmp_path):
    root = write_multi_scene(tmp_path / "ms")
    assert _refused(capsys, monkeypatch, root, "--scenario", str(DEFAULT_SCENARIO), "--snapshots", "1"), \
        "a single-scene build was written into a multi-scene root"
    assert not (root / "low" / "manifest.json").exists()
