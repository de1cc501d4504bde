"""The dataset builder: shard contents, resume after an interruption, determinism, info/show."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from somv2v.world.dataset import load_samples, load_shard, read_manifest, shard_name
from somv2v.errors import DatasetError

pytestmark = pytest.mark.rt


def test_shards_hold_features_labels_paths_and_scatterers(small_dataset, world_low):
    root, _ = small_dataset
    man = read_manifest(root, "low")
    assert len(man["links"]) == 18 and man["objects"] == world_low.object_names
    z = load_shard(root / "low" / shard_name(3))
    L = 18
    assert z["features"].shape == (L, 3, 80, 80) and z["features"].dtype == np.float16
    assert z["labels"].shape == (L, 10, 10) and np.all(z["labels"] >= 0)
    assert z["path_offsets"][-1] == len(z["path_delay"]) == len(z["path_gain"]) == len(z["path_kind"])
    assert z["scat_offsets"][-1] == len(z["scatterers"]) == len(z["scat_object"])
    # scatterers lie on the meshes and never on the ground plane
    mesh, owner = world_low.mesh_at(3)
    _, dist, _ = trimesh.proximity.closest_point(mesh, z["scatterers"][::5].astype(float))
    assert dist.max() < 0.02
    assert not np.any(z["scat_object"] == world_low.object_index["ground"])
    # the label counts the scatterers that are inside the VR and the box
    area = (z["boxes"][:, 2] - z["boxes"][:, 0]) * (z["boxes"][:, 3] - z["boxes"][:, 1]) / 100
    counts = z["labels"].sum((1, 2)) * area
    assert np.allclose(counts, np.round(counts), atol=1e-3)
    assert np.all(counts <= np.diff(z["scat_offsets"]) + 1e-3) and counts.sum() > 18
    # density integrates to the valid point count
    fa = (z["boxes"][:, 2] - z["boxes"][:, 0]) * (z["boxes"][:, 3] - z["boxes"][:, 1]) / 6400
    assert np.allclose(z["features"][:, 0].astype(float).sum((1, 2)) * fa, z["n_valid"], rtol=2e-3)


def test_resume_rebuilds_only_missing_shards_identically(small_dataset, scenario):
    from somv2v.world.dataset import build_dataset
    root, cfg = small_dataset
    d = root / "low"
    victim = d / shard_name(4)
    before = load_shard(victim)
    mtimes = {p.name: p.stat().st_mtime_ns for p in d.glob("snap_*.npz")}
    victim.unlink()
    (d / (shard_name(5) + ".tmp999")).write_bytes(b"half a shard")  # an interrupted write
    r = build_dataset(root, scenario, ["low"], list(range(1, 7)), cfg, workers=1, progress=False)
    assert r["built"] == 1
    after = load_shard(victim)
    for k in ("features", "labels", "boxes", "path_delay", "scatterers"):
        assert np.array_equal(before[k], after[k]), k
    assert not list(d.glob("*.tmp*"))
    for p in d.glob("snap_*.npz"):
        if p.name != victim.name:
            assert p.stat().st_mtime_ns == mtimes[p.name]


def test_resume_refuses_other_settings(small_dataset, scenario):
    from somv2v.world.dataset import BuildConfig, build_dataset
    root, _ = small_dataset
    with pytest.raises(DatasetError, match="other settings"):
        build_dataset(root, scenario, ["low"], [1], BuildConfig(scat_max_paths=8), workers=1, progress=False)


def test_split_has_no_shared_snapshots(small_dataset):
    root, _ = small_dataset
    tr = load_samples(root, "low", "train")
    va = load_samples(root, "low", "val")
    assert set(tr["snapshot"]).isdisjoint(va["snapshot"])
    assert len(tr["features"]) % 18 == 0


def test_info_and_show_commands(small_dataset, tmp_path):
    root, _ = small_dataset
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "info", "--data", str(root), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)[0]
    assert info["samples"] == 6 * 18 and 0 < info["label_zero_fraction"] < 1
    png = tmp_path / "show.png"
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "show", "--data", str(root), "--vtd", "low",
                        "--snapshot", "2", "--link", "Car1-Car3", "--out", str(png)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "show", "--data", str(root),
                        "--link", "Car9-Car1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Car9-Car1" in r.stderr and "Traceback" not in r.stderr


def test_missing_dataset_is_a_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "info", "--data", str(tmp_path / "none")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no dataset here" in r.stderr and "Traceback" not in r.stderr


def test_relabel_switches_the_scatterer_definition_and_back_exactly(small_dataset, scenario, tmp_path):
    import shutil

    from somv2v.world.dataset import build_dataset
    from somv2v.world.relabel import relabel_dataset
    src, cfg = small_dataset
    root = tmp_path / "copy"
    shutil.copytree(src, root)  # the other tests keep the original
    built = {s: load_shard(root / "low" / shard_name(s)) for s in range(1, 7)}
    assert all(str(z["label_paths"]) == "specular" for z in built.values())
    r = relabel_dataset(root, ["low"], "all", workers=1, progress=False)
    assert r["rewritten"] == 6 and read_manifest(root, "low")["config"]["scat_paths"] == "all"
    z_all = load_shard(root / "low" / shard_name(3))
    # the all-kinds label holds the specular scatterers and the diffuse ones on top
    assert np.all(z_all["labels"].sum((1, 2)) >= built[3]["labels"].sum((1, 2)) - 1e-6)
    assert len(z_all["scatterers"]) > len(built[3]["scatterers"])
    # a build into a dataset labelled otherwise is refused, and the message names the fix
    with pytest.raises(DatasetError, match="dataset relabel"):
        build_dataset(root, scenario, ["low"], [1], cfg, workers=1, progress=False)
    assert relabel_dataset(root, ["low"], "all", workers=1, progress=False)["skipped"] == 6  # resumable
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "relabel", "--data", str(root), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "6 shards rewritten" in r.stdout, r.stderr
    for s, z in built.items():  # relabelled from the stored paths == written by the build
        back = load_shard(root / "low" / shard_name(s))
        for k in ("scatterers", "scat_object", "scat_offsets", "features", "path_gain"):
            assert np.array_equal(back[k], z[k]), (s, k)
        # same counts per cell; the density differs by float32 rounding only (the build divides by
        # the float64 box area, the relabel by the stored float32 box)
        assert np.array_equal(back["labels"] > 0, z["labels"] > 0)
        assert np.allclose(back["labels"], z["labels"], rtol=1e-5, atol=0), s
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "relabel", "--data", str(root),
                        "--paths", "diffuse"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--paths 'diffuse'" in r.stderr and "Traceback" not in r.stderr


def test_relabel_converts_a_legacy_passband_dataset(small_dataset, tmp_path):
    """Issue 11: a dataset built before the gain convention holds Sionna's passband ``a``; relabel
    converts its path gains to baseband and records the convention (shards, then manifest)."""
    import json
    import shutil

    from somv2v import FC
    from somv2v.world.dataset import write_shard
    from somv2v.world.relabel import relabel_dataset
    src, _ = small_dataset
    root = tmp_path / "legacy"
    shutil.copytree(src, root)
    built = {s: load_shard(root / "low" / shard_name(s)) for s in range(1, 7)}
    assert all(str(z["gain_convention"]) == "baseband" for z in built.values())
    for s, z in built.items():   # make it look like an old build: passband gains, no field
        old = {k: v for k, v in z.items() if k != "gain_convention"}
        old["path_gain"] = (z["path_gain"] * np.exp(2j * np.pi * np.mod(FC * z["path_delay"], 1.0))).astype(np.complex64)
        write_shard(root / "low" / shard_name(s), old)
    m = json.loads((root / "low" / "manifest.json").read_text())
    m.pop("gain_convention")
    (root / "low" / "manifest.json").write_text(json.dumps(m))
    r = relabel_dataset(root, ["low"], "specular", workers=1, progress=False)
    assert r["rewritten"] == 6            # labels were current, the gains were not
    assert read_manifest(root, "low")["gain_convention"] == "baseband"
    for s, z in built.items():
        back = load_shard(root / "low" / shard_name(s))
        assert str(back["gain_convention"]) == "baseband"
        np.testing.assert_allclose(back["path_gain"], z["path_gain"], rtol=0, atol=1e-6 * np.abs(z["path_gain"]).max())


def test_a_single_scene_build_can_hold_the_scene_out_whole(tmp_path, monkeypatch):
    """`dataset build --role test` (issue 11, held-out worlds): a few windows of a held-out scene are
    built as a single-scene dataset whose every snapshot is in the test split."""
    import somv2v.world.dataset as ds
    from runtime.cli import main
    from somv2v.world.split import SPLITS
    seen = {}

    def fake_build(root, scenario, vtds, snapshots, cfg=None, workers=2, progress=True, ray_address=None,
                   role="train"):
        seen.update(role=role, snapshots=snapshots)
        seen["split"] = ds.role_split(scenario.snapshots, cfg, role)
        return {"wall_s": 0.0, "bytes": 0, "built": 0, "samples": 0}

    monkeypatch.setattr(ds, "build_dataset", fake_build)
    assert main(["dataset", "build", "--role", "test", "--vtd", "low", "--snapshots", "101:109",
                 "--out", str(tmp_path / "d"), "--quiet"]) == 0
    assert seen["role"] == "test" and seen["snapshots"] == list(range(101, 110))
    assert set(seen["split"].tolist()) == {SPLITS.index("test")}
    assert main(["dataset", "build", "--vtd", "low", "--snapshots", "1:3", "--out", str(tmp_path / "e"),
                 "--quiet"]) == 0
    assert seen["role"] == "train" and len(set(seen["split"].tolist())) > 1   # default: the block split
