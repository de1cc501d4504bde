"""Review of the simulated sensor: a vehicle type whose LiDAR mount is on its own roof (mount z = the type's
height, a common way to write "on the roof") or inside its body gave an empty cloud at every sweep, without a
word: every ray, the upward ones too, was taken as a hit on the ego vehicle (a ray leaving the roof hit it at
t ~ 0) and self-filtered. Fixed: the scenario is refused in one line (ScenarioError naming the mount), or a
mount on the roof sees the world with its upward channels."""

from pathlib import Path

import numpy as np
import yaml

from somv2v.errors import SomError


def _scenario(mount):
    from somv2v.world.scenario import DEFAULT_SCENARIO, parse_scenario
    raw = yaml.safe_load(DEFAULT_SCENARIO.read_text())
    raw["vehicle_types"]["car"]["mount"] = mount
    return parse_scenario(raw, Path("roof_mount.yaml"))


def test_lidar_on_the_roof_sees_the_world_or_is_refused():
    from somv2v.world.lidar import LidarSimulator
    from somv2v.world.scene import World
    try:
        sc = _scenario([0.0, 0.0, 1.45])   # the car is 1.45 m high: the sensor sits on its roof
    except SomError:
        return   # refused: fine
    scan = LidarSimulator(World(sc, "low")).scan("Car1", 1)
    up = scan.ring[scan.points[:, 2] > 0] if len(scan.points) else np.array([], np.uint8)
    # the 6 channels above the horizon (+1.7 .. +15 deg) cannot hit the roof they start from
    assert len(scan.points) > 1000 and len(set(up.tolist())) >= 6, \
        f"{len(scan.points)} points, upward rings {sorted(set(up.tolist()))}"


def test_lidar_inside_its_own_body_is_refused():
    """A mount inside the body (z = 1.0 m in a 1.45 m car) can see nothing: the file should say so."""
    import pytest
    with pytest.raises(SomError, match="mount"):
        _scenario([0.0, 0.0, 1.0])
