"""Review (offline ML CLI): `somv2v train --seed -1` ends in numpy's ValueError traceback (after the data are
loaded) instead of one line; every other bad number of train is refused up front."""
import pytest

pytest.importorskip("torch")

from tests.synthetic_datasets import write_single_scene
from tests.test_bad_input_cli import one_line_error


def test_negative_seed_is_one_line(capsys, tmp_path):
    root = write_single_scene(tmp_path / "ds")
    try:
        one_line_error(capsys, ["train", "--data", str(root), "--vtd", "low", "--epochs", "1", "--threads", "1",
                                "--seed", "-1", "--out", str(tmp_path / "run"), "--quiet"], "--seed")
    except ValueError as e:   # what happens now: numpy's "expected non-negative integer" escapes
        pytest.fail(f"traceback: ValueError: {e}")
