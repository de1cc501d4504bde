"""Review (offline ML CLI): `dataset show` and `channel fit` / `channel validate` on a multi-scene dataset root (what
`dataset build --scenarios ...` writes, README's reference recipe) stop with false statements: show says the snapshot
"is not in the dataset (it has none)" naming ROOT/<vtd>/snap_N.npz, a path that never exists in that format, while
ROOT/<scene>/<vtd>/ holds it; channel fit says "no ray-traced dataset ... run `somv2v dataset build`". Neither has a
way to name the scene, nor says to pass --data ROOT/<scene> (which works)."""
from somv2v.errors import SomError
from tests.synthetic_datasets import write_multi_scene
from tests.test_bad_input_cli import one_line_error


def test_dataset_show_on_a_multi_scene_root_does_not_claim_the_snapshot_is_missing(tmp_path):
    from somv2v.world.show import show_link
    root = write_multi_scene(tmp_path / "ms", (("sA", "train"),))
    assert (root / "sA" / "low" / "snap_00001.npz").exists()
    try:
        show_link(root, "low", 1, "Car1-Car2", tmp_path / "show.png")
    except SomError as e:
        msg = str(e)
        assert "it has none" not in msg and "sA" in msg, msg


def test_channel_fit_on_a_multi_scene_root_does_not_claim_there_is_no_dataset(capsys, tmp_path):
    root = write_multi_scene(tmp_path / "ms", (("sA", "train"),))
    err = one_line_error(capsys, ["channel", "fit", "--data", str(root), "--out", str(tmp_path / "p.json"),
                                  "--no-figures", "--vartheta-snapshots", "0"])
    assert "no ray-traced dataset" not in err and "sA" in err, err
