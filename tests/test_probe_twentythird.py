"""Options that hung, were ignored or contradicted another stop a command with one line (a CLI probe, 23rd
session). Each case here was a hang, a silent acceptance or a wrong result before."""
from pathlib import Path

import pytest

from tests.test_bad_input_cli import one_line_error

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("cmd", ["evaluate", "train"])
def test_threads_are_bounded(capsys, tmp_path, cmd):
    # `evaluate --threads 100000` hung; the scar node bounds its threads at 256 too
    if cmd == "train":
        pytest.importorskip("torch")
    one_line_error(capsys, [cmd, "--data", str(tmp_path), "--vtd", "low", "--threads", "100000"],
                   "--threads 100000", "0..256")


@pytest.mark.parametrize("argv,needles", [
    (["--occ-threshold", "0.3"], ("--occ-threshold", "occ-count head")),
    (["--occ-loss", "bce"], ("--occ-loss", "occ-count head")),
    (["--count-loss", "l1", "--head", "softplus"], ("--count-loss", "softplus head")),
    (["--distill", "0.5"], ("--distill 0.5", "--teacher")),
    (["--epochs", "2", "--milestones", "10"], ("--milestones", "last epoch is 2")),
    (["--epochs", "2", "--milestones", "1,2"], ("after epoch 2",)),
])
def test_train_refuses_options_it_would_ignore(capsys, tmp_path, argv, needles):
    pytest.importorskip("torch")
    one_line_error(capsys, ["train", "--data", str(tmp_path), "--vtd", "low", *argv], *needles)


def test_train_fills_in_the_occ_count_defaults(monkeypatch, tmp_path):
    pytest.importorskip("torch")
    import somv2v.scar.train as T
    from runtime.cli import main as cli_main
    seen = {}

    def fake_train(cfg, *a, **kw):
        seen["cfg"] = cfg
        return tmp_path / "best.pt"
    monkeypatch.setattr(T, "train", fake_train)
    assert cli_main(["train", "--data", str(tmp_path), "--vtd", "low", "--head", "occ-count", "--target", "count",
                     "--epochs", "3", "--milestones", "2", "--out", str(tmp_path / "run")]) == 0
    c = seen["cfg"]
    assert (c.occ_loss, c.count_loss, c.occ_threshold, c.distill, c.milestones) == ("focal", "poisson", 0.5, 0.0, [2])


@pytest.mark.parametrize("argv,needle", [
    (["--foxglove", "OUT", "--storage", "sqlite3"], "--storage sqlite3 is for --ros2"),
    (["--ros2", "OUT", "--max-points", "10"], "--max-points 10 is for --foxglove"),
    (["--ros2", "OUT", "--force"], "--force is for --foxglove"),
])
def test_bag_export_refuses_the_other_formats_options(capsys, tmp_path, argv, needle):
    from runtime.cli import main as cli_main
    bag = tmp_path / "s.mcap"
    assert cli_main(["bag", "sim", "--seconds", "0.1", str(bag)]) == 0
    capsys.readouterr()
    argv = [str(tmp_path / "out.mcap") if a == "OUT" else a for a in argv]
    one_line_error(capsys, ["bag", "export", *argv, str(bag)], needle)
    assert not (tmp_path / "out.mcap").exists()


def test_bag_sim_refuses_less_than_a_frame_and_says_where_it_cut(capsys, tmp_path):
    from runtime.cli import main as cli_main
    one_line_error(capsys, ["bag", "sim", "--seconds", "0.04", str(tmp_path / "a.mcap")],
                   "shorter than one frame", "0.1 s")
    assert not (tmp_path / "a.mcap").exists()
    assert cli_main(["bag", "sim", "--seconds", "1e12", "--first-snapshot", "1499", str(tmp_path / "b.mcap")]) == 0
    out = capsys.readouterr().out
    assert "cut at the scenario's end: snapshots 1499..1500" in out, out
