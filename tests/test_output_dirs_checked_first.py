"""Review (offline ML CLI): `evaluate --figures DIR` and `channel validate --out DIR` where a part of DIR is a file
are refused only after the whole evaluation ("Not a directory" / "File exists", rc 2), against somv2v/outputs.py's
rule that output paths are checked before the work (evaluate checks --json, and --figures only when it is a file
itself)."""
import pytest

from tests.synthetic_datasets import write_single_scene
from tests.test_bad_input_cli import one_line_error


def _never(*a, **k):
    raise AssertionError("the work started before its output folder was checked")


def test_evaluate_figures_under_a_file_is_refused_before_the_evaluation(capsys, monkeypatch, tmp_path):
    import somv2v.scar.evaluate
    monkeypatch.setattr(somv2v.scar.evaluate, "evaluate", _never)
    (tmp_path / "f").write_text("x")
    one_line_error(capsys, ["evaluate", "--data", str(tmp_path), "--figures", str(tmp_path / "f" / "figs")],
                   "--figures")


def test_channel_validate_out_under_a_file_is_refused_before_the_validation(capsys, monkeypatch, tmp_path):
    import somv2v.channel.rtdata as R
    monkeypatch.setattr(R.RTDataset, "__init__", _never)
    root = write_single_scene(tmp_path / "ds")
    (tmp_path / "f").write_text("x")
    one_line_error(capsys, ["channel", "validate", "--data", str(root), "--windows", "1", "--no-fcf", "--no-3gpp",
                            "--out", str(tmp_path / "f" / "val")], "--out")
