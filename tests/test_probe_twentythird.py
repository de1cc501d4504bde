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
