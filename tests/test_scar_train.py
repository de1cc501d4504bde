"""Training end to end on the small ray-traced dataset: count target, checkpoints, export, evaluate."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import HAVE_TORCH

pytestmark = [pytest.mark.rt, pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")]


def test_count_target_is_the_scatterer_number_per_cell(small_dataset):
    from somv2v.scar.train import load_split, target_counts
    root, _ = small_dataset
    tr = load_split(root, ["low"], "train")
    c = target_counts(tr)
    assert np.allclose(c, np.round(c), atol=1e-3) and c.max() >= 1
    assert np.array_equal(c > 0.5, tr["labels"] > 0)


def test_train_export_evaluate_with_the_count_target(small_dataset, tmp_path):
    root, _ = small_dataset
    run, onnx = tmp_path / "run", tmp_path / "m.onnx"
    cmd = [sys.executable, "-m", "runtime.cli", "train", "--data", str(root), "--vtd", "low", "--epochs", "2",
           "--threads", "1", "--target", "count", "--out", str(run), "--export", str(onnx), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "parity" in r.stdout or "relative error" in r.stdout
    hist = json.loads((run / "history.json").read_text())
    assert [h["epoch"] for h in hist] == [1, 2] and all(np.isfinite(h["val_loss"]) for h in hist)
    from somv2v.scar.infer import ScarModel
    m = ScarModel.load(onnx)
    assert m.target == "count" and m.metadata["train_config"]["target"] == "count"
    # resume with other settings is refused by name
    r = subprocess.run(cmd[:-7] + ["--target", "density", "--out", str(run), "--resume", "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "other settings" in r.stderr and "Traceback" not in r.stderr
    out = tmp_path / "eval.json"
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "evaluate", "--model", str(onnx), "--data", str(root),
                        "--vtd", "low", "--split", "val", "--json", str(out),
                        "--figures", str(tmp_path / "fig")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())["vtd"]["low"]
    assert 0 <= res["model"]["p_cla"] <= 1 and res["all-zero"]["p_reg"] == 0.0
    assert res["label_paths"] == "specular"
    for png in ("scar_breakdown.png", "scar_example_low.png"):
        assert (tmp_path / "fig" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
