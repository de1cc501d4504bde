"""The scenario generator and the physical validation of scenario files."""

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from somv2v.errors import ScenarioError
from somv2v.world.generate import KINDS, generate_scenario, write_scenario
from somv2v.world.scenario import load_scenario, parse_scenario
from somv2v.world.validate import check_scenario, scenario_problems

ROOT = Path(__file__).resolve().parents[1]


def _parse(raw, name="gen.yaml"):
    return parse_scenario(copy.deepcopy(raw), Path(name))


@pytest.mark.parametrize("kind", KINDS)
def test_generated_scenarios_are_valid_on_many_seeds(kind):
    for seed in range(8):
        raw = generate_scenario(seed, kind)
        sc = _parse(raw)
        assert scenario_problems(sc) == [], (kind, seed)
        assert len(sc.links) == 18 and len(sc.link_vehicles()) == 6
        assert len(sc.vtd["low"]) < len(sc.vtd["medium"]) < len(sc.vtd["high"])
        # the link vehicles exist in every density, like Table I's Car1-Car6
        for names in sc.vtd.values():
            assert set(sc.link_vehicles()) <= set(names)
        assert sc.buildings and len(sc.trees.positions()) > 0
        assert sc.kind == kind and len(sc.streets) == (1 if kind == "straight" else 2)


def test_generator_is_deterministic_per_seed_and_varies_across_seeds():
    a, b = generate_scenario(5, "crossroad"), generate_scenario(5, "crossroad")
    assert yaml.safe_dump(a) == yaml.safe_dump(b)
    c = generate_scenario(6, "crossroad")
    assert a["buildings"] != c["buildings"] and a["vehicles"] != c["vehicles"]
    widths = {generate_scenario(s, "tjunction")["streets"][0]["lane_width"] for s in range(6)}
    assert len(widths) > 1  # street widths are drawn, not fixed


def test_validation_finds_overlaps_off_lane_vehicles_and_buildings_in_streets():
    raw = generate_scenario(1, "crossroad")
    assert scenario_problems(_parse(raw)) == []
    # a second vehicle placed on top of Car1
    bad = copy.deepcopy(raw)
    bad["vehicles"]["Car2"].update(start=list(raw["vehicles"]["Car1"]["start"]),
                                   velocity=list(raw["vehicles"]["Car1"]["velocity"]))
    assert any("Car1" in p and "Car2" in p and "overlap" in p for p in scenario_problems(_parse(bad)))
    # a vehicle between two lanes
    bad = copy.deepcopy(raw)
    x, y = bad["vehicles"]["Car1"]["start"]
    bad["vehicles"]["Car1"]["start"] = [x, y + 0.45 * bad["streets"][0]["lane_width"]]
    assert any("Car1 is not on a lane" in p for p in scenario_problems(_parse(bad)))
    # a building in the middle of the street
    bad = copy.deepcopy(raw)
    bad["buildings"].append({"name": "blocker", "footprint": [60, -2, 70, 2], "height": 10, "material": "brick"})
    assert any("blocker reaches into street" in p for p in scenario_problems(_parse(bad)))
    with pytest.raises(ScenarioError, match="gen.yaml"):
        check_scenario(_parse(bad))


def test_the_shipped_crossroad_passes_the_physical_checks(scenario):
    assert scenario_problems(scenario) == []


def test_write_refuses_an_invalid_scenario_and_writes_nothing(tmp_path):
    raw = generate_scenario(2, "straight")
    raw["vehicles"]["Car3"]["start"] = list(raw["vehicles"]["Car4"]["start"])
    raw["vehicles"]["Car3"]["velocity"] = list(raw["vehicles"]["Car4"]["velocity"])
    out = tmp_path / "bad.yaml"
    with pytest.raises(ScenarioError):
        write_scenario(raw, out)
    assert not out.exists() and not list(tmp_path.iterdir())


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "runtime.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)


def test_cli_generate_show_validate(tmp_path):
    out = tmp_path / "t.yaml"
    r = _cli("scenario", "generate", "--seed", "4", "--kind", "tjunction", "--out", str(out))
    assert r.returncode == 0, r.stderr
    sc = load_scenario(out)
    assert sc.kind == "tjunction"
    r = _cli("scenario", "show", str(out), "--vtd", "medium", "--snapshot", "700", "--out", str(tmp_path / "t.png"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    r = _cli("scenario", "validate", str(out))
    assert r.returncode == 0 and "ok" in r.stdout
    r = _cli("scenario", "generate", "--seed", "3", "--count", "2", "--kind", "straight", "--out", str(tmp_path / "many"))
    assert r.returncode == 0 and len(list((tmp_path / "many").glob("straight_s*.yaml"))) == 2
    # an invalid file: one line on stderr, exit 2, no traceback
    raw = yaml.safe_load(out.read_text())
    raw["vehicles"]["Car5"]["start"] = list(raw["vehicles"]["Car6"]["start"])
    raw["vehicles"]["Car5"]["velocity"] = list(raw["vehicles"]["Car6"]["velocity"])
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    r = _cli("scenario", "validate", str(bad))
    assert r.returncode == 2 and "overlap" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("scenario", "show", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "no such scenario file" in r.stderr


def test_generated_world_builds_meshes_with_its_trees(tmp_path):
    from somv2v.world.scene import World
    sc = load_scenario(write_scenario(generate_scenario(0, "straight"), tmp_path / "s.yaml"))
    w = World(sc, "high")
    n_trees = sum(o.name.startswith("tree_") for o in w.static)
    assert n_trees == len(sc.trees.positions()) > 0
    assert len(w.vehicles) == len(sc.vtd["high"])
    v, f, owner = w.arrays_at(500)
    assert len(f) == len(owner) and np.isfinite(v).all()


def test_a_vehicle_that_leaves_its_street_is_named_with_the_snapshot_it_leaves_at():
    """A layouts probe (22nd session): "not on a lane ... (start ...)" for a car that left its 500 m street at
    snapshot 350, as if its start were wrong."""
    raw = generate_scenario(11, "straight")
    st = raw["streets"][0]
    v = raw["vehicles"]["Car1"]
    axis = 0 if st["axis"] == "x" else 1
    speed = v["velocity"][axis]
    assert speed != 0
    # drive it to 20 m past the street's end at the last snapshot
    end = st["extent"][1] if speed > 0 else st["extent"][0]
    steps = v["move"][1] - v["move"][0]
    v["velocity"][axis] = (end + (20 if speed > 0 else -20) - v["start"][axis]) / steps
    probs = [p for p in scenario_problems(_parse(raw)) if "Car1 is not on a lane" in p]
    assert probs and "from snapshot" in probs[0] and "at its start" not in probs[0], probs


def test_cli_generate_refuses_an_existing_file_and_a_non_yaml_name(tmp_path):
    # it replaced somv2v/data/crossroad.yaml without a word, and `--out g.txt` made a folder g.txt/ (a CLI probe,
    # 23rd session)
    out = tmp_path / "w.yaml"
    out.write_text("# mine\n")
    r = _cli("scenario", "generate", "--seed", "1", "--kind", "straight", "--out", str(out))
    assert r.returncode == 2 and "exists" in r.stderr and "--force" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and out.read_text() == "# mine\n"
    r = _cli("scenario", "generate", "--seed", "1", "--kind", "straight", "--out", str(out), "--force")
    assert r.returncode == 0, r.stderr
    assert load_scenario(out).kind == "straight"
    r = _cli("scenario", "generate", "--seed", "1", "--kind", "straight", "--out", str(tmp_path / "g.txt"))
    assert r.returncode == 2 and "FILE.yaml" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "g.txt").exists()
    many = tmp_path / "many"   # a folder: every file is checked before the first is written
    many.mkdir()
    (many / "straight_s2.yaml").write_text("# mine\n")
    r = _cli("scenario", "generate", "--seed", "1", "--count", "2", "--kind", "straight", "--out", str(many))
    assert r.returncode == 2 and "straight_s2.yaml: exists" in r.stderr, r.stderr
    assert not (many / "straight_s1.yaml").exists()
