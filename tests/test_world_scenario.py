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
