"""Background vehicles as extra link ends of the training scenes (issue 10, item 1)."""

import json

import numpy as np
import pytest

from tests.conftest import HAVE_SIONNA
from somv2v.world.background_links import BACKGROUND_STREET, background_ends, dataset_scenario, with_background_links


def test_extra_links_join_the_closest_background_vehicles_one_direction_only(scenario):
    ends = scenario.link_vehicles()
    sc = with_background_links(scenario, "high", 2)
    own, extra = sc.links[:len(scenario.links)], sc.links[len(scenario.links):]
    assert own == scenario.links                      # the scene's own links first, unchanged
    assert len(extra) == 2 * len(ends) + 1            # each extra vehicle to every link vehicle, and to each other
    chosen = background_ends(scenario, "high", 2)
    assert len(set(chosen)) == 2 and not set(chosen) & set(ends) and set(chosen) <= set(scenario.vtd["high"])
    assert all(ln.street == BACKGROUND_STREET and ln.tx in chosen for ln in extra)
    pairs = {(ln.tx, ln.rx) for ln in sc.links}
    assert not any((rx, tx) in pairs for tx, rx in pairs if tx in chosen)  # no reverse twins
    # "closest": every chosen vehicle is nearer the link vehicles, on average over the run, than any other.
    def mean_dist(n):
        s = np.arange(1, scenario.snapshots + 1, 10)
        p = np.array([scenario.vehicles[n].centre(k)[:2] for k in s])
        q = np.array([[scenario.vehicles[e].centre(k)[:2] for e in ends] for k in s])
        return np.linalg.norm(q - p[:, None], axis=-1).mean()
    others = [n for n in scenario.vtd["high"] if n not in ends and n not in chosen]
    assert max(mean_dist(n) for n in chosen) <= min(mean_dist(n) for n in others) + 1.0  # 1 m: a coarser average


def test_only_training_scenes_of_a_vtd_with_traffic_get_them(scenario):
    assert dataset_scenario(scenario, "high", 2, "val") is scenario
    assert dataset_scenario(scenario, "high", 2, "test") is scenario
    assert dataset_scenario(scenario, "high", 0, "train") is scenario
    assert dataset_scenario(scenario, "low", 2, "train") is scenario  # low VTD: the link vehicles only
    n_bg = len(scenario.vtd["medium"]) - len(scenario.link_vehicles())
    assert len(background_ends(scenario, "medium", 99)) == n_bg     # capped at what the VTD has
    assert with_background_links(scenario, "medium", 1).links == with_background_links(scenario, "medium", 1).links


def test_a_build_without_them_writes_the_same_manifest_as_before(tmp_path, scenario):
    """Datasets built before the option existed must still resume: the default writes no new key."""
    from somv2v.world.dataset import BuildConfig, prepare_vtd_dir
    d = prepare_vtd_dir(tmp_path / "a", scenario, "high", BuildConfig(), "train")
    man = json.loads((d / "manifest.json").read_text())
    assert "background_ends" not in man["config"] and len(man["links"]) == len(scenario.links)
    d = prepare_vtd_dir(tmp_path / "b", scenario, "high", BuildConfig(background_ends=1), "train")
    man = json.loads((d / "manifest.json").read_text())
    assert man["config"]["background_ends"] == 1 and len(man["links"]) == len(scenario.links) + 6
    assert man["streets"][-6:] == [BACKGROUND_STREET] * 6
    d = prepare_vtd_dir(tmp_path / "c", scenario, "high", BuildConfig(background_ends=1), "val")
    assert len(json.loads((d / "manifest.json").read_text())["links"]) == len(scenario.links)


def test_cli_refuses_a_negative_count(tmp_path, capsys):
    from runtime.cli import main
    assert main(["dataset", "build", "--background-ends", "-1", "--out", str(tmp_path / "d"), "--quiet"]) != 0
    assert "--background-ends must be >= 0" in capsys.readouterr().err


@pytest.mark.rt
@pytest.mark.skipif(not HAVE_SIONNA, reason="needs Sionna RT (the `rt` extra)")
def test_a_background_link_is_built_and_regenerated_like_the_scenes_own(tmp_path, scenario):
    """The shard holds the extra links with features and labels, and CloudSource (which the point
    layers and point augmentation use) regenerates the very clouds they were computed from."""
    from somv2v.scar.augment import CloudSource
    from somv2v.scar.features import extract_features
    from somv2v.world.dataset import BuildConfig, build_dataset, load_shard, read_manifest, shard_name
    cfg = BuildConfig(split_block=2, split_guard=0, rt_samples_per_src=5_000, background_ends=1)
    r = build_dataset(tmp_path, scenario, ["medium"], [3], cfg, workers=1, progress=False)
    n = len(scenario.links) + len(scenario.link_vehicles())
    assert r["samples"] == n
    man = read_manifest(tmp_path, "medium")
    z = load_shard(tmp_path / "medium" / shard_name(3))
    assert len(man["links"]) == n and z["features"].shape[0] == n and z["labels"].shape[0] == n
    assert len(z["path_offsets"]) == n + 1 and len(z["scat_offsets"]) == n + 1
    src = CloudSource(tmp_path, "medium")
    links = src.links()
    assert [f"{t}-{r_}" for t, r_ in links] == man["links"]
    clouds = src.clouds(3)
    for li in (0, n - 1):  # one of the scene's own links, one background link
        tx, rx = links[li]
        f = extract_features(clouds[tx], clouds[rx], z["tx_pos"][li], z["rx_pos"][li], src.features)
        np.testing.assert_array_equal(f.maps.astype(np.float16), z["features"][li])
    # the extra link's antenna is on its background vehicle
    from somv2v.world.scene import World
    bg = links[-1][0]
    np.testing.assert_allclose(z["tx_pos"][-1], World(scenario, "medium").vehicles[bg].mount_world(3), atol=1e-5)
    # the ray tracer solved it: the LoS or a reflection reaches the extra link too
    assert z["path_offsets"][-1] > z["path_offsets"][-2]
    # `dataset show` draws a background link (it regenerates that link's clouds, not a scene link's)
    from runtime.cli import main
    png = tmp_path / "bg.png"
    assert main(["dataset", "show", "--data", str(tmp_path), "--vtd", "medium", "--snapshot", "3",
                 "--link", man["links"][-1], "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
