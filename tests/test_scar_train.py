"""Training end to end on the small ray-traced dataset: count target, checkpoints, export, evaluate."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import HAVE_TORCH

pytestmark = [pytest.mark.rt, pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")]


def train_killed_after_epoch_1(monkeypatch, cfg, root, out) -> None:
    """Train, and stop as a kill -9 would right after epoch 1's checkpoint (last.pt is written, nothing after)."""
    import somv2v.scar.train as T
    real = T._save_atomic

    def kill(obj, path):
        real(obj, path)
        if path.name == "last.pt" and obj["epoch"] == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(T, "_save_atomic", kill)
    with pytest.raises(KeyboardInterrupt):
        T.train(cfg, root, out, progress=False)
    monkeypatch.setattr(T, "_save_atomic", real)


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


def test_ema_weights_are_validated_exported_and_resumed(small_dataset, tmp_path, monkeypatch):
    """--ema: best.pt holds the moving average (not the trained weights, which raw_best.pt and last.pt
    keep), each history row scores both, and a run killed after its first epoch and resumed ends bit
    for bit where the uninterrupted run ends, average included."""
    import torch

    import somv2v.scar.train as T
    from somv2v.errors import ModelError
    root, _ = small_dataset
    cfg = T.TrainConfig(vtds=["low"], epochs=2, threads=1, target="count", head="occ-count", occ_loss="bce", seed=3,
                        ema=0.9)
    best = T.train(cfg, root, tmp_path / "a", progress=False)
    hist = json.loads((tmp_path / "a" / "history.json").read_text())
    assert all(np.isfinite(h["raw_val_loss"]) and h["raw_val_loss"] != h["val_loss"] for h in hist)
    ck, last, raw = (torch.load(tmp_path / "a" / f, weights_only=False) for f in ("best.pt", "last.pt", "raw_best.pt"))
    assert raw["best_val"] == min(h["raw_val_loss"] for h in hist)
    avg = {k[len("module."):]: v for k, v in last["ema"].items() if k.startswith("module.")}
    assert set(avg) == set(last["model"]) and any(not torch.equal(avg[k], last["model"][k]) for k in avg)
    if ck["best_epoch"] == 2:   # best.pt is the average of the last step, not the trained weights
        assert all(torch.equal(ck["model"][k], avg[k]) for k in avg)
    # killed right after epoch 1's checkpoint, then resumed
    train_killed_after_epoch_1(monkeypatch, cfg, root, tmp_path / "b")
    T.train(cfg, root, tmp_path / "b", resume=True, progress=False)
    lb = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    for part in ("model", "ema"):
        for k in last[part]:
            assert torch.equal(lb[part][k], last[part][k]), (part, k)
    assert json.loads((tmp_path / "b" / "history.json").read_text())[1]["raw_val_loss"] == hist[1]["raw_val_loss"]
    with pytest.raises(ModelError, match="ema"):
        T.TrainConfig(ema=1.0).check()


def test_a_diverged_training_stops_in_one_line(small_dataset, tmp_path):
    """`--lr 1e12`: val loss inf, P_reg -7e40 %, and rc 0 with "best checkpoint" (a CLI probe, 23rd session)."""
    root, _ = small_dataset
    run, onnx = tmp_path / "run", tmp_path / "m.onnx"
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "train", "--data", str(root), "--vtd", "low",
                        "--epochs", "2", "--threads", "1", "--lr", "1e12", "--out", str(run), "--export", str(onnx),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "epoch 1:" in r.stderr and "--lr" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "best checkpoint" not in r.stdout
    assert not (run / "best.pt").exists() and not onnx.exists()
