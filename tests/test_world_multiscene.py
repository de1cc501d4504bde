"""Multi-scene datasets: held-out scenes, sub-sampling, resume and refusal, Ray = process pool,
and ray-traced geometry that does not depend on the order snapshots are solved in."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from somv2v.errors import DatasetError

pytestmark = pytest.mark.rt

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ROOT / "scenarios/reference/train/straight_s100.yaml"
TEST = ROOT / "scenarios/reference/test/tjunction_s300.yaml"
HAVE_RAY = importlib.util.find_spec("ray") is not None


def _cfg():
    from somv2v.world.dataset import BuildConfig
    return BuildConfig(rt_samples_per_src=5000, split_block=2, split_guard=0)


@pytest.fixture(scope="module")
def multiscene(tmp_path_factory):
    if importlib.util.find_spec("sionna") is None:
        pytest.skip("needs Sionna RT (the `rt` extra)")
    from somv2v.world.dataset import build_scenes, scene_list
    root = tmp_path_factory.mktemp("ms")
    scenes = scene_list({"train": [TRAIN], "test": [TEST]})
    r = build_scenes(root, scenes, ["low"], every=1000, cfg=_cfg(), workers=2, progress=False)
    return root, scenes, r


def test_held_out_scene_is_never_in_train_or_val(multiscene):
    from somv2v.world.dataset import load_samples, read_manifest, read_scenes
    root, scenes, r = multiscene
    assert r["scenes"] == 2 and r["snapshots"] == 4 and r["built"] == 4  # snapshots 1 and 1001 per scene
    names = [s["name"] for s in read_scenes(root)]
    test_idx = names.index(TEST.stem)
    for split in ("train", "val"):
        z = load_samples(root, "low", split)
        assert test_idx not in set(z["scene"].tolist()), split
    z = load_samples(root, "low", "test")
    held = z["scene"] == test_idx
    assert held.sum() == 2 * 18  # every snapshot of the held-out scene, all links
    man = read_manifest(root / TEST.stem, "low")
    assert man["role"] == "test" and set(man["split"]) == {2}
    assert read_manifest(root, "low")["scenes"][test_idx]["role"] == "test"


def test_rebuild_resumes_and_other_scenes_are_refused(multiscene):
    from somv2v.world.dataset import build_scenes, scene_list
    root, scenes, _ = multiscene
    r = build_scenes(root, scenes, ["low"], every=1000, cfg=_cfg(), workers=1, progress=False)
    assert r["built"] == 0
    swapped = scene_list({"train": [TEST], "test": [TRAIN]})
    with pytest.raises(DatasetError, match="other scenes"):
        build_scenes(root, swapped, ["low"], every=1000, cfg=_cfg(), workers=1, progress=False)
    with pytest.raises(DatasetError, match="other scenes"):
        build_scenes(root, scenes, ["low"], every=500, cfg=_cfg(), workers=1, progress=False)


def test_a_rerun_adds_scenes_and_equals_a_dataset_built_at_once(multiscene, tmp_path):
    """Held-out test scenes are built after a model is chosen (issue 10): adding them to the
    dataset the model was trained on must give what building all scenes at once gives, and must
    not touch the scenes already there."""
    from somv2v.world.dataset import BuildConfig, build_scenes, load_shard, read_scenes, scene_list, shard_paths
    root, _, _ = multiscene
    out = tmp_path / "grown"
    r = build_scenes(out, scene_list({"train": [TRAIN]}), ["low"], every=1000, cfg=_cfg(), workers=1,
                     progress=False)
    assert r["added"] == 0 and r["built"] == 2
    first = {p: p.stat().st_mtime_ns for p in shard_paths(out / TRAIN.stem, "low")}
    with pytest.raises(DatasetError, match="not given as before"):  # dropping the scene there: refused
        build_scenes(out, scene_list({"test": [TEST]}), ["low"], every=1000, cfg=_cfg(), workers=1, progress=False)
    with pytest.raises(DatasetError, match="other settings"):  # other build settings: refused, nothing added
        build_scenes(out, scene_list({"train": [TRAIN], "test": [TEST]}), ["low"], every=1000,
                     cfg=BuildConfig(rt_samples_per_src=5000, split_block=3, split_guard=0), workers=1,
                     progress=False)
    assert [s["name"] for s in read_scenes(out)] == [TRAIN.stem] and not (out / TEST.stem).exists()
    r = build_scenes(out, scene_list({"train": [TRAIN], "test": [TEST]}), ["low"], every=1000, cfg=_cfg(),
                     workers=1, progress=False)
    assert r["added"] == 1 and r["built"] == 2 and r["scenes"] == 2
    assert [(s["name"], s["role"]) for s in read_scenes(out)] == [(TRAIN.stem, "train"), (TEST.stem, "test")]
    assert {p: p.stat().st_mtime_ns for p in shard_paths(out / TRAIN.stem, "low")} == first
    for scene in (TRAIN.stem, TEST.stem):
        for a, b in zip(shard_paths(out / scene, "low"), shard_paths(root / scene, "low"), strict=True):
            za, zb = load_shard(a), load_shard(b)
            assert sorted(za) == sorted(zb) and all(np.array_equal(za[k], zb[k]) for k in za), (scene, a.name)
    r = build_scenes(out, scene_list({"test": [TEST], "train": [TRAIN]}), ["low"], every=1000, cfg=_cfg(),
                     workers=1, progress=False)  # the same scenes, given in another order: a resume
    assert r["added"] == 0 and r["built"] == 0


def test_labels_of_a_generated_scene_keep_their_invariants(multiscene):
    import trimesh

    from somv2v.scar.features import FeatureConfig, in_vr
    from somv2v.world.dataset import load_shard, shard_name
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scene import World
    root, _, _ = multiscene
    z = load_shard(root / TEST.stem / "low" / shard_name(1001))
    assert z["path_kind"].shape[1] == 3  # specular paths to depth 3
    w = World(load_scenario(TEST), "low")
    assert len(z["scatterers"]) > 0
    mesh, _ = w.mesh_at(1001)
    _, dist, _ = trimesh.proximity.closest_point(mesh, z["scatterers"].astype(float))
    assert dist.max() < 0.02  # on a surface
    assert not np.any(z["scat_object"] == w.object_index["ground"])  # never on the ground
    area = (z["boxes"][:, 2] - z["boxes"][:, 0]) * (z["boxes"][:, 3] - z["boxes"][:, 1]) / 100
    counts = z["labels"].sum((1, 2)) * area
    for i in range(len(counts)):  # the label counts exactly the scatterers inside the VR and the box
        sc = z["scatterers"][z["scat_offsets"][i]:z["scat_offsets"][i + 1]].astype(float)
        b = z["boxes"][i]
        inside = in_vr(sc, z["tx_pos"][i], z["rx_pos"][i], FeatureConfig()) if len(sc) else np.zeros(0, bool)
        if len(sc):
            inside &= (sc[:, 0] >= b[0]) & (sc[:, 0] <= b[2]) & (sc[:, 1] >= b[1]) & (sc[:, 1] <= b[3])
        assert abs(counts[i] - inside.sum()) < 1e-3


def test_dataset_info_per_scene_through_the_cli(multiscene):
    root, _, _ = multiscene
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "info", "--data", str(root), "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert {(x["scene"], x["role"]) for x in rows} == {(TRAIN.stem, "train"), (TEST.stem, "test")}
    held = next(x for x in rows if x["scene"] == TEST.stem)
    assert held["split"] == {"train": 0, "val": 0, "test": 36}


def test_cli_refuses_mixing_single_and_multi_scene_options(tmp_path):
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "build", "--scenarios", str(TRAIN),
                        "--snapshots", "1:5", "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 2 and "--scenarios builds whole scenes" in r.stderr
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "build", "--scenarios", str(tmp_path / "nope"),
                        "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "no such scenario file or folder" in r.stderr


def test_ray_traced_geometry_does_not_depend_on_solve_order():
    """Found while comparing Ray with the pool: Sionna's position setter moves a mesh by a
    float32 offset from where it is, so a snapshot solved after others came out different in
    the 7th digit from the same snapshot solved first."""
    if importlib.util.find_spec("sionna") is None:
        pytest.skip("needs Sionna RT (the `rt` extra)")
    from somv2v.world.raytrace import RayTracer, RTConfig
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scene import World
    w = World(load_scenario(TRAIN), "low")
    cfg = RTConfig(max_depth=2, samples_per_src=5000)
    a = RayTracer(w, cfg)
    for s in (1, 900):
        a.solve(s)
    after = a.solve(1200)
    fresh = RayTracer(w, cfg).solve(1200)
    for name in after:
        for k in ("delay", "gain", "vertices"):
            x, y = getattr(after[name], k), getattr(fresh[name], k)
            assert x.shape == y.shape and np.array_equal(np.sort(x.ravel()), np.sort(y.ravel())), (name, k)


@pytest.mark.slow
def test_ray_and_the_process_pool_write_identical_shards(multiscene, tmp_path):
    if not HAVE_RAY:
        pytest.skip("needs Ray (the `ray` extra)")
    from somv2v.world.dataset import build_scenes, load_shard
    root, scenes, _ = multiscene
    out = tmp_path / "ray"
    build_scenes(out, scenes, ["low"], every=1000, cfg=_cfg(), progress=False, ray_address="local")
    a = sorted(p.relative_to(root) for p in root.rglob("snap_*.npz"))
    b = sorted(p.relative_to(out) for p in out.rglob("snap_*.npz"))
    assert a == b and len(a) == 4
    for rel in a:
        za, zb = load_shard(root / rel), load_shard(out / rel)
        assert za.keys() == zb.keys()
        for k in za:
            assert np.array_equal(za[k], zb[k]), (rel, k)


def test_ray_address_nobody_answers_stops_with_one_line(tmp_path):
    if not HAVE_RAY:
        pytest.skip("needs Ray (the `ray` extra)")
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "build", "--scenario", str(TEST), "--vtd", "low",
                        "--snapshots", "1:2", "--split-block", "2", "--out", str(tmp_path / "d"), "--ray", "127.0.0.1:1",
                        "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "no Ray cluster answers" in r.stderr and "Traceback" not in r.stderr


def test_scar_training_loader_reads_scenes_and_never_a_held_out_one_for_training(multiscene):
    from somv2v.scar.data import load_split
    root, _, _ = multiscene
    opened = []
    tr = load_split(root, ["low"], "train", opened=opened)
    assert set(tr["scene"]) == {TRAIN.stem}
    assert all(TEST.stem not in str(p) for p in opened)
    te = load_split(root, ["low"], "test")
    assert TEST.stem in set(te["scene"]) and (te["scene"] == TEST.stem).sum() == 2 * 18


def test_evaluate_pools_held_out_layouts_apart_from_seen_ones(multiscene):
    from somv2v.scar.evaluate import evaluate, format_table
    from somv2v.scar.infer import DEFAULT_MODEL
    root, _, _ = multiscene
    res = evaluate(DEFAULT_MODEL, root, ["low"], "test", threads=1)
    lay = res["vtd"]["low"]["layouts"]
    assert lay["held-out"]["model"]["samples"] == 2 * 18  # every snapshot of the test scene
    seen = lay["seen"]
    assert seen is None or seen["model"]["samples"] + lay["held-out"]["model"]["samples"] == \
        res["vtd"]["low"]["model"]["samples"]
    assert "held-out layouts (scenes never trained on)" in format_table(res)


def test_a_damaged_shard_in_one_scene_is_an_error_not_a_skipped_scene(multiscene, tmp_path):
    import shutil

    from somv2v.scar.data import load_split
    from somv2v.world.dataset import load_samples, shard_name
    root, _, _ = multiscene
    copy = tmp_path / "ms"
    shutil.copytree(root, copy)
    (copy / TEST.stem / "low" / shard_name(1001)).write_bytes(b"not a shard")
    with pytest.raises(DatasetError, match="unreadable shard"):
        load_samples(copy, "low", "test")
    with pytest.raises(DatasetError, match="unreadable shard"):
        load_split(copy, ["low"], "test")
