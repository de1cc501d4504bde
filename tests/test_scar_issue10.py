"""Issue 10 end to end on the small ray-traced dataset: evaluation that tells the truth, selection
that never reads the test split, regenerated LiDAR, and every new training option through
train -> export -> evaluate -> the live pipeline."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import HAVE_TORCH

pytestmark = pytest.mark.rt


def _copy(small_dataset, tmp_path_factory, name, split=None, scenes=None) -> Path:
    root, _ = small_dataset
    dst = tmp_path_factory.mktemp(name)
    shutil.copytree(root / "low", dst / "low")
    man = json.loads((dst / "low" / "manifest.json").read_text())
    if split is not None:
        man["split"] = [split(i + 1) for i in range(len(man["split"]))]
        (dst / "low" / "manifest.json").write_text(json.dumps(man))
    if scenes is not None:  # the multi-scene format: a `scene` per shard
        for p in sorted((dst / "low").glob("snap_*.npz")):
            with np.load(p) as z:
                arr = {k: z[k] for k in z.files}
            arr["scene"] = np.str_(scenes(int(p.stem.split("_")[1])))
            np.savez_compressed(p, **arr)
    return dst


@pytest.fixture(scope="module")
def three_splits(small_dataset, tmp_path_factory):
    """Snapshots 1-2 train, 3-4 validation, 5-6 test."""
    return _copy(small_dataset, tmp_path_factory, "ds3", split=lambda s: 0 if s <= 2 else (1 if s <= 4 else 2))


@pytest.fixture(scope="module")
def test_only(small_dataset, tmp_path_factory):
    return _copy(small_dataset, tmp_path_factory, "dstest", split=lambda s: 2,
                 scenes=lambda s: "crossroad" if s <= 3 else "crossroad-bis")


def _evaluate(data, *extra):
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "evaluate", "--data", str(data), "--vtd", "low",
                        "--threads", "1", *extra], capture_output=True, text=True, timeout=300)
    return r


def test_evaluate_runs_on_a_test_only_dataset_and_names_the_model(test_only, tmp_path):
    # before issue 10: exit 2 with "no shards in split train", and the title said "(None)"
    out = tmp_path / "e.json"
    r = _evaluate(test_only, "--json", str(out))
    assert r.returncode == 0, r.stderr
    title = r.stdout.splitlines()[0]
    assert "scar_default.onnx" in title and "None" not in title
    res = json.loads(out.read_text())
    row = res["vtd"]["low"]
    # no train split: the occupancy baseline takes its density from the model's metadata, and a
    # model without it (the default before the multi-scene model) gets none: said, not invented
    from somv2v.scar.infer import DEFAULT_MODEL, ScarModel
    if "occupancy_baseline_density" in ScarModel.load(DEFAULT_MODEL).metadata:
        assert row["lidar-occupancy"] is not None and res["lidar_occupancy_density_from"] == "model metadata"
    else:
        assert row["lidar-occupancy"] is None and res["lidar_occupancy_density_from"].startswith("none")
    m = row["model"]
    for k in ("p_cla", "recall", "false_alarm", "p_reg", "p_reg_count", "p_reg_all"):
        assert k in m
    assert set(m["gt0"]) == {"p_cla", "breakdown", "recall", "false_alarm"}
    assert m["gt0"]["recall"] >= m["recall"]  # "> 0" is the looser rule
    # moving and static links: the crossroad's first snapshots have every car moving
    assert row["subsets"]["moving"]["model"]["samples"] + (row["subsets"]["static"] or {"model": {"samples": 0}}
                                                           )["model"]["samples"] == m["samples"]
    # one block per scene, adding up to the whole
    sc = row["scenes"]
    assert set(sc) == {"crossroad", "crossroad-bis"}
    assert sum(b["model"]["samples"] for b in sc.values()) == m["samples"] == 6 * 18
    assert "scene crossroad-bis" in r.stdout


def test_regenerated_lidar_gives_back_the_stored_maps(small_dataset):
    from somv2v.scar.augment import PointStore
    from somv2v.scar.data import load_split
    from somv2v.scar.features import extract_features, scatterer_label
    root, _ = small_dataset
    d = load_split(root, ["low"], "train", keys=("features", "labels", "boxes", "tx_pos", "rx_pos", "n_valid"))
    ps = PointStore.build(root, ["low"], d)
    assert [len(ps.valid(i)) for i in range(len(d["labels"]))] == d["n_valid"].tolist()
    for i in range(0, len(d["labels"]), 7):
        f = extract_features(ps.valid(i), np.zeros((0, 3)), d["tx_pos"][i], d["rx_pos"][i])
        ref = d["features"][i].astype(np.float32)
        np.testing.assert_allclose(f.maps, ref, rtol=2e-3, atol=1e-2)  # float16 storage
        lab, _ = scatterer_label(ps.scatterers[i], d["boxes"][i], d["tx_pos"][i], d["rx_pos"][i])
        np.testing.assert_allclose(lab, d["labels"][i], rtol=1e-5)


@pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")
def test_training_inputs_with_point_layers_equal_stack_layers_and_are_kept(small_dataset):
    """train.inputs keeps each sample's point layers (specular, specular2) once computed: the kept
    rows equal stack_layers on the regenerated points, also the second time they are asked for."""
    from somv2v.scar.augment import PointStore
    from somv2v.scar.data import load_split
    from somv2v.scar.features import stack_layers
    from somv2v.scar.train import inputs
    root, _ = small_dataset
    d = load_split(root, ["low"], "train", keys=("features", "labels", "boxes", "tx_pos", "rx_pos"))
    ps = PointStore.build(root, ["low"], d)
    layers = ("specular", "specular2", "antennas")
    idx = np.arange(0, len(d["labels"]), 5)
    ref = stack_layers(d["features"][idx], d["boxes"][idx], d["tx_pos"][idx], d["rx_pos"][idx], layers,
                       [ps.valid(i) for i in idx])
    first = inputs(d, idx, layers, ps)
    assert len(ps._extra) == len(idx)
    np.testing.assert_array_equal(first, ref)
    np.testing.assert_array_equal(inputs(d, idx, layers, ps), ref)
    assert first[:, 3].max() > 0.5 and first[:, 4].max() > 0.0  # the layers are not empty


@pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")
def test_model_selection_never_reads_the_test_split(three_splits, tmp_path, monkeypatch):
    from somv2v.scar.train import TrainConfig, train
    read = []
    real = np.load

    def spy(path, *a, **k):
        read.append(Path(path))
        return real(path, *a, **k)

    monkeypatch.setattr(np, "load", spy)
    opened = []
    cfg = TrainConfig(vtds=["low"], epochs=2, threads=1, target="count", head="softplus", select="p_reg",
                      layers=["antennas"], reverse="max")
    best = train(cfg, three_splits, tmp_path / "run", progress=False, opened=opened)
    assert best.exists()
    snaps = sorted({int(p.stem.split("_")[1]) for p in read if p.name.startswith("snap_")})
    assert snaps == [1, 2, 3, 4] and sorted({int(p.stem.split("_")[1]) for p in opened}) == [1, 2, 3, 4]
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    import torch
    ck = torch.load(best, weights_only=False)
    # best.pt is the epoch with the best validation P_reg
    assert ck["epoch"] == max(hist, key=lambda h: h["val_p_reg"])["epoch"] and ck["select"] == "p_reg"
    assert ck["data"]["train"]["reverse"]["pairs"] == 2 * 9


@pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")
def test_every_new_option_trains_exports_evaluates_and_runs_live(three_splits, tmp_path):
    run, onnx = tmp_path / "run", tmp_path / "m.onnx"
    cmd = [sys.executable, "-m", "runtime.cli", "train", "--data", str(three_splits), "--vtd", "low",
           "--epochs", "2", "--threads", "1", "--target", "count", "--head", "occ-count",
           "--layers", "antennas,excess,occupancy,cell_size,mirror", "--select", "p_reg_all", "--reverse", "mean",
           "--frozen-stride", "3", "--augment", "--weight-decay", "1e-4", "--ema", "0.99",
           "--point-aug", "prob=0.5,yaw_deg=180,translate_m=5,box_jitter=0.1,dropout=0.3,noise_m=0.02",
           "--out", str(run), "--export", str(onnx), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    from somv2v.scar.infer import ScarModel
    m = ScarModel.load(onnx)
    assert m.layers == ("antennas", "excess", "occupancy", "cell_size", "mirror") and m.channels == 9
    assert m.metadata["head"] == "occ-count" and m.metadata["select"] == "p_reg_all"
    assert m.metadata["train_config"]["point_aug"]["yaw_deg"] == 180 and m.metadata["train_config"]["ema"] == 0.99
    assert m.metadata["occupancy_baseline_density"] > 0
    out = tmp_path / "e.json"
    r = _evaluate(three_splits, "--model", str(onnx), "--reverse", "mean", "--json", str(out))
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["lidar_occupancy_density_from"] == "model metadata"
    assert res["vtd"]["low"]["model"]["samples"] == 2 * 9  # test snapshots 5-6, reverse twins merged
    assert "head occ-count" in r.stdout.splitlines()[0]
    # the live pipeline asks the model for its layers and feeds it 9 channels; the wire keeps the paper's 3
    from nodes.scar import FramePipeline, fake_scans, select_links
    from somv2v.world.scenario import load_scenario
    links = select_links(load_scenario(), "all")
    scans = fake_scans(sorted({v for _, a, b in links for v in (a, b)}), seed=1)
    maps = FramePipeline(links, m).run(scans, 5)
    assert len(maps) == 18 and maps[0].features.shape == (3, 80, 80)
    assert np.all(np.isfinite(maps[0].density))


@pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")
def test_a_student_trains_on_its_teachers_occupancy(three_splits, tmp_path):
    """--teacher: the teachers' mean occupancy on the training samples is what teacher_targets
    gives, the student trains with it and records it; a teacher with other layers is refused."""
    import torch

    from somv2v.errors import ModelError
    from somv2v.scar.train import (TrainConfig, load_checkpoint, occupancy_probability, prepare_split,
                                   teacher_targets, train)
    base = dict(vtds=["low"], epochs=1, threads=1, target="count", head="occ-count", occ_loss="bce",
                layers=["antennas"], augment=True)
    t1 = train(TrainConfig(**base, seed=1), three_splits, tmp_path / "t1", progress=False)
    t2 = train(TrainConfig(**base, seed=2), three_splits, tmp_path / "t2", progress=False)
    cfg = TrainConfig(**base, teachers=[str(t1), str(t2)], distill=0.5)
    tr, _ = prepare_split(three_splits, cfg, "train")
    soft = teacher_targets(cfg, tr)
    one = [occupancy_probability(load_checkpoint(t)[0], tr) for t in (t1, t2)]
    assert soft.shape == tr["labels"].shape and np.allclose(soft, (one[0] + one[1]) / 2, atol=1e-6)
    assert not np.allclose(one[0], one[1])  # two seeds: the mean is not either teacher
    best = train(cfg, three_splits, tmp_path / "student", progress=False)
    ck = torch.load(best, weights_only=False)
    assert ck["train_config"]["teachers"] == [str(t1), str(t2)] and ck["train_config"]["distill"] == 0.5
    # the soft target reaches the gradient: the same seed without teachers ends elsewhere
    plain = torch.load(train(TrainConfig(**base), three_splits, tmp_path / "plain", progress=False), weights_only=False)
    assert any(not torch.equal(plain["model"][k], ck["model"][k]) for k in ck["model"])
    with pytest.raises(ModelError, match="layers"):
        train(TrainConfig(**{**base, "layers": ["excess"]}, teachers=[str(t1)], distill=0.5), three_splits,
              tmp_path / "bad", progress=False)


def test_reverse_twins_have_identical_features_but_not_always_the_same_label(small_dataset):
    """Review finding 3 on ray-traced data: A->B and B->A have bit-identical features, yet some
    labels differ (2 of 54 pairs in this build); --reverse max/mean makes the label reciprocal."""
    from somv2v.scar.data import load_split, reverse_links
    root, _ = small_dataset
    parts = [load_split(root, ["low"], sp) for sp in ("train", "val")]  # this build has no test snapshots
    d = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    n = len(d["labels"])
    out, st = reverse_links(d, "max")
    assert st["pairs"] == n // 2 and st["features_differ"] == 0
    assert st["label_differs"] >= 1  # the finding
    assert len(out["labels"]) == n // 2
    # the merged label holds every scatterer cell of both directions
    for i in range(len(out["labels"])):
        j = np.flatnonzero((d["snapshot"] == out["snapshot"][i]) & np.all(d["tx_pos"] == out["rx_pos"][i], 1)
                           & np.all(d["rx_pos"] == out["tx_pos"][i], 1))
        assert len(j) == 1 and np.all(out["labels"][i] >= d["labels"][j[0]])


@pytest.fixture(scope="module")
def two_scenes(small_dataset, tmp_path_factory):
    """A multi-scene root: scene "seen" (role train: snapshots 1-4 train, 5-6 val) and scene
    "unseen" (role val: every snapshot in the validation split, none in training)."""
    root, _ = small_dataset
    dst = tmp_path_factory.mktemp("ms2")
    for name, split in (("seen", lambda s: 0 if s <= 4 else 1), ("unseen", lambda s: 1)):
        shutil.copytree(root / "low", dst / name / "low")
        man = json.loads((dst / name / "low" / "manifest.json").read_text())
        man["split"] = [split(i + 1) for i in range(len(man["split"]))]
        (dst / name / "low" / "manifest.json").write_text(json.dumps(man))
    (dst / "scenes.json").write_text(json.dumps({"format_version": 1, "scenes": [
        {"name": "seen", "scenario": None, "role": "train", "kind": "crossroad"},
        {"name": "unseen", "scenario": None, "role": "val", "kind": "crossroad"}]}))
    return dst


@pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")
def test_selection_on_held_out_validation_scenes_and_best_by_every_criterion(two_scenes, three_splits, tmp_path):
    # Before: --select could only use the pooled validation split (the training scenes' own
    # validation blocks included), and a selection ablation needed one training per criterion.
    import torch

    from somv2v.errors import ModelError
    from somv2v.scar.train import SELECT, TrainConfig, train
    cfg = TrainConfig(vtds=["low"], epochs=3, threads=1, target="count", select="heldout_p_reg", lr=3e-3)
    best = train(cfg, two_scenes, tmp_path / "run", progress=False)
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    # 6 snapshots x 18 links of "unseen" are held out, 2 x 18 of "seen" are its validation blocks
    assert all(h["val_heldout_samples"] == 6 * 18 for h in hist)
    ck = torch.load(best, weights_only=False)
    assert ck["select"] == "heldout_p_reg" and ck["samples"]["val"] == 8 * 18
    assert ck["epoch"] == max(hist, key=lambda h: h["val_heldout_p_reg"])["epoch"]
    # best_by/ holds the best checkpoint under every criterion, each labelled with its criterion
    for c in SELECT:
        b = torch.load(tmp_path / "run" / "best_by" / f"{c}.pt", weights_only=False)
        key = (lambda h: -h["val_loss"]) if c == "loss" else (lambda h, c=c: h[f"val_{c}"])
        assert b["select"] == c and b["epoch"] == max(hist, key=key)["epoch"]
    # a dataset without held-out validation scenes: refused by name, not selected on nothing
    with pytest.raises(ModelError, match="held-out validation scenes"):
        train(TrainConfig(vtds=["low"], epochs=1, threads=1, select="heldout_p_cla"), three_splits,
              tmp_path / "run1", progress=False)
