"""The channel validation's urban-speed crossroad is a physical world: the shipped crossroad with its time compressed.

Its first version cut each movement window to the original's snapshot count, not its distance, so the
sped-up cars drove 12 times as far and through each other (Car5 and S5 at snapshot 43, inside the
validation's windows 1-45)."""
from pathlib import Path

import numpy as np
import pytest

from somv2v.world.scenario import load_scenario
from somv2v.world.validate import scenario_problems
from tests.benchmark_scripts import load_benchmark

ROOT = Path(__file__).resolve().parents[1]
URBAN = ROOT / "somv2v" / "data" / "crossroad_urban.yaml"
CROSSROAD = ROOT / "somv2v" / "data" / "crossroad.yaml"


def test_the_shipped_urban_crossroad_passes_scenario_validate():
    assert scenario_problems(load_scenario(URBAN)) == []


def test_the_shipped_urban_crossroad_is_what_the_script_writes():
    """So that it cannot drift from its recipe (or from the crossroad it is made of)."""
    assert URBAN.read_text() == load_benchmark("urban_scenario").urban_variant(CROSSROAD.read_text(), 12.0, 150, 150.0)


def test_each_urban_snapshot_shows_the_crossroad_at_scale_times_the_time():
    urban, orig = load_scenario(URBAN), load_scenario(CROSSROAD)
    scale, checked = 12, 0
    for name, v in urban.vehicles.items():
        o = orig.vehicles[name]
        for s in range(1, v.move_end + 1):   # within the urban window (the extent may stop it sooner)
            t = 1 + (s - 1) * scale
            if t > orig.snapshots:
                break
            np.testing.assert_allclose(v.centre(s), o.centre(t), atol=1e-3, err_msg=f"{name} at snapshot {s}")
            checked += 1
        # the urban vehicle never goes beyond the original's end point
        end = o.centre(o.move_end)
        assert np.linalg.norm(v.centre(urban.snapshots) - o.centre(1)) <= np.linalg.norm(end - o.centre(1)) + 1e-6, name
    assert checked > 1000


def test_the_script_refuses_to_write_a_variant_whose_cars_collide(tmp_path, monkeypatch):
    mod = load_benchmark("urban_scenario")
    out = tmp_path / "u.yaml"
    # the first version's rule (the snapshot count, not the distance) comes back
    monkeypatch.setattr(mod, "urban_variant", lambda text, *a: URBAN.read_text().replace("move: [1, 27]", "move: [1, 150]"))
    monkeypatch.setattr("sys.argv", ["urban_scenario.py", "--out", str(out)])
    with pytest.raises(SystemExit, match="not physical: vehicles Car5 and S5 overlap"):
        mod.main()
    assert not out.exists()
