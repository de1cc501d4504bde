"""Review (offline ML CLI): evaluate and train regenerate the LiDAR of a dataset's snapshots from its scenario file
(point layers: the shipped model's specular / sbr layers, --point-aug) without checking the scenario_sha256 the
manifest records. A scenario edited after the build (every building 3 m tall) silently changed the shipped model's
held-out recall from 77.4 to 69.3 % on the same dataset, while `dataset show` refuses the same file ("checksum
differs"). Only the link names are compared (somv2v/scar/augment.py CloudSource._sim)."""
import hashlib
import json
import re
from dataclasses import asdict

import pytest

from somv2v.errors import SomError
from somv2v.world.scenario import DEFAULT_SCENARIO, load_scenario


def test_point_regeneration_refuses_a_scenario_changed_since_the_build(tmp_path):
    from somv2v.scar.augment import CloudSource
    from somv2v.world.dataset import BuildConfig
    sc_path = tmp_path / "world.yaml"
    text = DEFAULT_SCENARIO.read_text()
    sc_path.write_text(text)
    built_sha = hashlib.sha256(sc_path.read_bytes()).hexdigest()
    links = [ln.name for ln in load_scenario(sc_path).links]
    d = tmp_path / "ds" / "low"
    d.mkdir(parents=True)
    (d / "manifest.json").write_text(json.dumps({
        "format_version": 1, "scenario": str(sc_path), "scenario_sha256": built_sha, "vtd": "low",
        "snapshots": 1500, "links": links, "config": asdict(BuildConfig()), "role": "train", "split": [0] * 1500}))
    # the world is edited after the build: every building 3 m tall
    sc_path.write_text(re.sub(r"height: [0-9.]+", "height: 3", text))
    assert hashlib.sha256(sc_path.read_bytes()).hexdigest() != built_sha
    src = CloudSource(tmp_path / "ds", "low")
    with pytest.raises(SomError):
        src.links()   # regenerating clouds from another world than the shards were built from
