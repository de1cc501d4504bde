"""Review (offline ML CLI): `somv2v export CKPT --out M.onnx` (and `train --export`) write M.onnx in place before the
parity check. When the check fails ("ONNX parity 1.16e-03 exceeds 1e-4", rc 2; seen on a one-epoch model of a
generated world, caused by max-pool near-ties on real val samples), the model that was at M.onnx (README's recipe
writes somv2v/data/scar_default.onnx this way) is already replaced by the one that failed. The .onnx re-cut path of
the same command writes to a temporary file and replaces --out only with a complete model."""
import pytest

torch = pytest.importorskip("torch")

from runtime.cli import main as cli_main
from tests.synthetic_datasets import write_single_scene


def test_a_failed_parity_check_leaves_the_previous_model_in_place(capsys, monkeypatch, tmp_path):
    import somv2v.scar.export as E
    import somv2v.scar.train as T
    root = write_single_scene(tmp_path / "ds")
    T.train(T.TrainConfig(vtds=["low"], epochs=1, threads=1), root, tmp_path / "run", progress=False)
    out = tmp_path / "m.onnx"
    out.write_bytes(b"the user's previous model")
    monkeypatch.setattr(E, "parity", lambda *a, **k: 1.16e-3)   # what the check measured on the generated world
    rc = cli_main(["export", str(tmp_path / "run" / "best.pt"), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "parity" in err
    assert out.read_bytes() == b"the user's previous model", "the model that failed its check replaced --out"
