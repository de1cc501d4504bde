"""`somv2v train --out RUN` over a run already there, without --resume, started over and wrote over its last.pt
and best.pt without a word (an hour of training on this machine): refused in one line, the run left as it was.
And `export CKPT --data DS` took its parity inputs from VTD "high" whatever the checkpoint was trained on, so a
model of a low-VTD dataset failed with "no ... high"; the default is now the checkpoint's first VTD."""
import pytest

pytest.importorskip("torch")

from runtime.cli import main as cli_main
from tests.synthetic_datasets import write_single_scene
from tests.test_bad_input_cli import one_line_error


def test_train_over_an_existing_run_without_resume_is_refused(capsys, tmp_path):
    root = write_single_scene(tmp_path / "ds")
    run = tmp_path / "run"
    base = ["train", "--data", str(root), "--vtd", "low", "--epochs", "1", "--threads", "1", "--out", str(run),
            "--quiet"]
    assert cli_main(base) == 0
    before = (run / "last.pt").read_bytes()
    capsys.readouterr()
    one_line_error(capsys, base, "--resume")
    assert (run / "last.pt").read_bytes() == before
    assert cli_main(base + ["--resume"]) == 0   # going on with it is what --resume is for


def test_export_with_data_takes_the_checkpoints_vtd(capsys, tmp_path):
    root = write_single_scene(tmp_path / "ds")   # low VTD only
    run = tmp_path / "run"
    assert cli_main(["train", "--data", str(root), "--vtd", "low", "--epochs", "1", "--threads", "1", "--out",
                     str(run), "--quiet"]) == 0
    out = tmp_path / "m.onnx"
    rc = cli_main(["export", str(run / "best.pt"), "--out", str(out), "--data", str(root)])
    err = capsys.readouterr().err
    assert "no scene has VTD 'high'" not in err and "high" not in err.split("parity")[0], err
    assert rc in (0, 2) and (rc == 0) == out.exists()
