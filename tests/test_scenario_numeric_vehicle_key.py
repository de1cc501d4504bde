"""Review (scenario validate): a vehicle named with digits only, written unquoted as YAML keys usually are
(`vehicles: {1: {...}}`), is refused with a message that contradicts itself:

    somv2v scenario validate s.yaml
    -> s.yaml: vehicles.1: a vehicle name is letters, digits and _ only (...)

"1" is digits only, a legal name (README: "Vehicle names are letters, digits and _"); the key is refused because
YAML read it as the integer 1 (`on:` likewise becomes `vehicles.True`). The one line should say what mends it
(the name is read as a number / boolean: quote it), not that digits are not allowed.
somv2v/world/scenario.py parse_scenario (valid_vehicle_name on a non-str key).
"""
import pytest

from somv2v.errors import ScenarioError
from somv2v.world.generate import generate_scenario
from somv2v.world.scenario import parse_scenario


@pytest.mark.parametrize("key", [1, True])
def test_a_vehicle_key_yaml_read_as_a_number_is_named_as_such(tmp_path, key):
    raw = generate_scenario(11, "tjunction")
    raw["vehicles"] = {(key if k == "Car1" else k): v for k, v in raw["vehicles"].items()}
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(raw, tmp_path / "s.yaml")
    msg = str(ei.value)
    assert "letters, digits and _ only" not in msg or "quote" in msg.lower(), msg
