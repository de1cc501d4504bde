"""Review (scenario validate): `somv2v scenario validate` says "ok (... no overlaps ...)" for a scenario with two
buildings on the same footprint, or a tree trunk standing inside a building. The generator never writes either
(somv2v/world/generate.py refuses overlapping footprints; none of the 38 shipped scenarios has one), so the
`scenario validate` help, "check scenario files: format, no overlaps, vehicles on lanes", promises to catch it;
somv2v/world/validate.py scenario_problems checks only vehicles against buildings/trees and each other.

    somv2v scenario generate --seed 11 --kind tjunction --out tj11.yaml
    (append a copy of buildings[0] under another name)
    somv2v scenario validate tj11_dup.yaml
    -> scenario validate: tj11_dup.yaml: ok (tjunction, 22 vehicles, 1500 snapshots, no overlaps, vehicles on lanes)
"""
import copy

import pytest

from somv2v.world.generate import generate_scenario
from somv2v.world.scenario import parse_scenario
from somv2v.world.validate import scenario_problems


def _scenario(mutate, tmp_path):
    raw = generate_scenario(11, "tjunction")
    mutate(raw)
    return parse_scenario(raw, tmp_path / "s.yaml")


def _dup_building(raw):
    b = copy.deepcopy(raw["buildings"][0])
    b["name"] = "copy_of_first"
    raw["buildings"].append(b)


def _tree_in_building(raw):
    x0, y0, x1, y1 = raw["buildings"][0]["footprint"]
    raw["trees"]["positions"].append([(x0 + x1) / 2, (y0 + y1) / 2])


@pytest.mark.parametrize("mutate", [_dup_building, _tree_in_building], ids=["same-footprint", "tree-in-building"])
def test_validate_flags_static_objects_that_overlap(mutate, tmp_path):
    sc = _scenario(mutate, tmp_path)
    assert scenario_problems(_scenario(lambda raw: None, tmp_path)) == []   # the generated base is valid
    probs = scenario_problems(sc)
    assert probs, "validate found nothing wrong (it prints: ok ... no overlaps)"
