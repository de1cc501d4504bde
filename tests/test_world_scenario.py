"""The scenario file: the paper's crossroad as data, and clear errors for malformed files."""

import subprocess
import sys

import numpy as np
import pytest
import yaml

from somv2v.errors import ScenarioError
from somv2v.world.scenario import DEFAULT_SCENARIO, load_scenario

TABLE_I = {  # vehicle: (vx, vy, vz) m/snapshot, movement end snapshot
    "Car1": ((0.0833, 0, 0), 300), "Car2": ((-0.1, 0, 0), 830), "Car3": ((-0.1, 0, 0), 950),
    "Car4": ((0, 0.07, 0), 1500), "Car5": ((0, -0.15, 0), 835), "Car6": ((0, 0.06, 0), 1500),
    "S5": ((0.05, 0, 0), 320), "S6": ((0, -0.1, 0), 480), "S14": ((-0.02, 0, 0), 1500),
}


def test_shipped_scenario_matches_the_paper(scenario):
    assert scenario.snapshots == 1500 and scenario.rate_hz == 10
    assert scenario.frequency_hz == 28e9 and scenario.bandwidth_hz == 2e9
    assert [len(scenario.vtd[k]) for k in ("high", "medium", "low")] == [20, 12, 6]
    cars = {f"Car{i}" for i in range(1, 7)}
    for k in ("high", "medium", "low"):
        assert cars <= set(scenario.vtd[k])
    assert len(scenario.links) == 18
    streets = [ln.street for ln in scenario.links]
    assert streets.count("horizontal") == streets.count("vertical") == streets.count("across") == 6
    for name, (vel, end) in TABLE_I.items():
        v = scenario.vehicles[name]
        assert v.velocity == pytest.approx(vel) and v.move_start == 1 and v.move_end == end


def test_vehicles_move_inside_their_window(scenario):
    v = scenario.vehicles["Car1"]
    x0 = v.centre(1)[0]
    assert v.centre(301)[0] - x0 == pytest.approx(0.0833 * 299)
    assert v.centre(1500)[0] == v.centre(300)[0]  # parked after its end snapshot
    assert np.allclose(v.velocity_mps(100, 10), [0.833, 0, 0])
    assert np.allclose(v.velocity_mps(400, 10), 0)
    assert v.yaw == pytest.approx(0.0)
    assert scenario.vehicles["Car5"].yaw == pytest.approx(-np.pi / 2)


def test_no_two_vehicles_overlap(scenario):
    vs = list(scenario.vehicles.values())
    for snap in range(1, 1501, 10):
        boxes = []
        for v in vs:
            c = v.centre(snap)
            half = (v.size[0] / 2, v.size[1] / 2) if abs(np.cos(v.yaw)) > 0.5 else (v.size[1] / 2, v.size[0] / 2)
            boxes.append((c[0] - half[0], c[1] - half[1], c[0] + half[0], c[1] + half[1]))
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                overlap = a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
                assert not overlap, f"{vs[i].name} and {vs[j].name} overlap at snapshot {snap}"


def _write(tmp_path, mutate):
    raw = yaml.safe_load(DEFAULT_SCENARIO.read_text())
    mutate(raw)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.mark.parametrize("mutate, field", [
    (lambda r: r.pop("snapshots"), "snapshots"),
    (lambda r: r["vehicles"]["Car1"].update(velocity=[1, 2]), "vehicles.Car1.velocity"),
    (lambda r: r["vehicles"]["Car2"].update(type="spaceship"), "vehicles.Car2.type"),
    (lambda r: r["buildings"][3].update(material="cheese"), "buildings[3].material"),
    (lambda r: r["buildings"][0].update(footprint=[10, 10, 5, 20]), "buildings[0].footprint"),
    (lambda r: r["vtd"]["low"].append("Nobody"), "vtd.low"),
    (lambda r: r["links"][0].update(rx="S1"), "links[0].rx"),
    (lambda r: r["vehicles"]["S3"].update(move=[1, 99999]), "vehicles.S3.move"),
    (lambda r: r["materials"]["glass"].update(scattering=1.5), "materials.glass.scattering"),
])
def test_malformed_scenario_names_field_and_file(tmp_path, mutate, field):
    p = _write(tmp_path, mutate)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(p) in str(e.value) and field in str(e.value)


def test_malformed_scenario_stops_the_command_without_traceback(tmp_path):
    p = _write(tmp_path, lambda r: r["vehicles"]["Car1"].pop("start"))
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "dataset", "build", "--scenario", str(p),
                        "--out", str(tmp_path / "ds"), "--quiet"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "vehicles.Car1.start" in r.stderr and str(p) in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "ds").exists()


def test_not_yaml_and_missing_file(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("name: [unclosed")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.yaml")


@pytest.mark.parametrize("mutate, field, hint", [
    (lambda r: r.update(frequncy_hz=5.9e9), "frequncy_hz", "did you mean 'frequency_hz'"),
    (lambda r: r["vehicles"]["Car1"].update(yaw_dg=90), "vehicles.Car1.yaw_dg", "did you mean 'yaw_deg'"),
    (lambda r: r["ground"].update(sise=[1, 1]), "ground.sise", "did you mean 'size'"),
    (lambda r: r["buildings"][2].update(hieght=3), "buildings[2].hieght", "did you mean 'height'"),
    (lambda r: r["links"][0].update(strret="x"), "links[0].strret", "did you mean 'street'"),
])
def test_a_misspelt_field_is_named_not_left_to_its_default(tmp_path, mutate, field, hint):
    """A layouts probe (22nd session): `frequncy_hz`, `streetz`, `yaw_dg` validated "ok" and fell back to their
    defaults (28 GHz, no streets, the velocity's heading) without a word."""
    p = _write(tmp_path, mutate)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert f"{field}: unknown field" in str(e.value) and hint in str(e.value), str(e.value)
    q = _write(tmp_path, lambda r: r.update(x_note="mine", generator={"seed": 1}))   # the user's own, provenance
    assert load_scenario(q).name


@pytest.mark.parametrize("name", ["car-a", "car a", "Car/1", ""])
def test_a_vehicle_name_that_cannot_name_a_topic_or_a_link_is_refused(tmp_path, name):
    """`car-a` made the link `car-a-car-b` ambiguous, and the scar workers split its two directions apart."""
    def rename(r):
        r["vehicles"][name] = r["vehicles"].pop("Car1")
        r["vtd"] = {k: [name if n == "Car1" else n for n in v] for k, v in r["vtd"].items()}
        r["links"] = [{**ln, "tx": name if ln["tx"] == "Car1" else ln["tx"],
                       "rx": name if ln["rx"] == "Car1" else ln["rx"]} for ln in r["links"]]
    with pytest.raises(ScenarioError, match="letters, digits and _ only"):
        load_scenario(_write(tmp_path, rename))


def test_diagonal_traffic_is_judged_by_the_footprints_not_their_boxes():
    """Two 4.5 x 1.8 m cars at 45 degrees, side by side 3.3 m apart (1.5 m clear): their axis-aligned boxes overlap,
    and the validator refused the layout. Still caught: the same cars 1.2 m apart, side by side (0.6 m overlap)."""
    import math

    from somv2v.world.validate import oriented_overlap
    yaw, half = math.pi / 4, (2.25, 0.9)
    side = np.array([-math.sin(yaw), math.cos(yaw)])
    assert not oriented_overlap(np.zeros(2), yaw, half, 3.3 * side, yaw, half)
    assert oriented_overlap(np.zeros(2), yaw, half, 1.2 * side, yaw, half)
    ahead = np.array([math.cos(yaw), math.sin(yaw)])
    assert not oriented_overlap(np.zeros(2), yaw, half, 4.6 * ahead, yaw, half)
    assert oriented_overlap(np.zeros(2), yaw, half, 4.4 * ahead, yaw, half)
    # a rotated car beside an axis-aligned building corner: clear, though its box reaches in
    assert not oriented_overlap(np.zeros(2), yaw, half, np.array([2.6, 2.6]), 0.0, (1.0, 1.0))


def test_a_generated_layout_rotated_45_degrees_validates(tmp_path):
    import math

    from somv2v.world.generate import generate_scenario
    from somv2v.world.scenario import parse_scenario
    from somv2v.world.validate import scenario_problems
    raw = generate_scenario(11, "straight")
    raw.pop("streets", None)
    raw["buildings"] = []
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    for v in raw["vehicles"].values():
        x, y = v["start"]
        v["start"] = [c * x - s * y, s * x + c * y]
        vx, vy, vz = v["velocity"]
        v["velocity"] = [c * vx - s * vy, s * vx + c * vy, vz]
    if raw.get("trees") and raw["trees"].get("positions"):
        raw["trees"]["positions"] = [[c * x - s * y, s * x + c * y] for x, y in raw["trees"]["positions"]]
    sc = parse_scenario(raw, tmp_path / "diag.yaml")
    assert [p for p in scenario_problems(sc) if "overlap" in p] == []


def test_a_world_far_from_the_origin_takes_a_ground_plane_centred_on_it(tmp_path):
    """A layouts probe (22nd session): the ground plane was always centred on the origin, so a world at x = 5 km
    needed 10 km of ground (and `scenario show` drew the streets as a sliver)."""
    from somv2v.world.scene import World
    from somv2v.world.validate import scenario_problems

    def shift(r, centre):
        for b in r["buildings"]:
            b["footprint"] = [b["footprint"][0] + 5000, b["footprint"][1], b["footprint"][2] + 5000, b["footprint"][3]]
        if r.get("trees") and r["trees"].get("positions"):
            r["trees"]["positions"] = [[x + 5000, y] for x, y in r["trees"]["positions"]]
        for v in r["vehicles"].values():
            v["start"] = [v["start"][0] + 5000, v["start"][1]]
        if centre:
            r["ground"]["centre"] = [5000.0, 0.0]
    far = load_scenario(_write(tmp_path, lambda r: shift(r, False)))
    assert any("leaves the ground plane" in p for p in scenario_problems(far, step=50))
    ok = load_scenario(_write(tmp_path, lambda r: shift(r, True)))
    assert ok.ground_centre == (5000.0, 0.0)
    assert not any("ground" in p for p in scenario_problems(ok, step=50))
    ground = World(ok, "low").static[0].mesh
    assert ground.bounds[0][0] == 5000.0 - 160.0 and ground.bounds[1][0] == 5000.0 + 160.0
