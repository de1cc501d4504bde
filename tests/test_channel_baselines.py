"""Baselines of the validation: random scatterer positions (the 3GPP ones: tests/test_channel_validate.py)."""
import numpy as np
import pytest

from somv2v.channel.baselines import RandomPositionsChannel
from somv2v.channel.params import ChannelParams
from somv2v.channel.tvtf import band

BOX = (-40.0, -20.0, 40.0, 20.0)


def test_random_positions_ignore_the_density_map_and_persist():
    p = ChannelParams(extra={"mean_scatterers_per_link": 25.0})
    f = np.zeros((3, 80, 80), np.float32)
    f[0], f[1] = 1.0, 5.0                     # LiDAR sees static surfaces everywhere
    a = RandomPositionsChannel(p, seed=3)
    d1 = np.zeros((10, 10)); d1[0, 0] = 5.0
    r1 = a.update(0.0, d1, BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [0, 0, 0], [0, 0, 0])
    r2 = a.update(0.1, np.zeros((10, 10)), BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [0, 0, 0], [0, 0, 0])
    n = r1.scatterers.shape[0]
    assert 5 < n < 60                          # Poisson(25), not the map's 5*32 = 160 in one cell
    np.testing.assert_allclose(r1.scatterers, r2.scatterers)   # the same positions next frame
    b = RandomPositionsChannel(p, seed=4).update(0.0, d1, BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [0, 0, 0], [0, 0, 0])
    assert b.scatterers.shape != r1.scatterers.shape or not np.allclose(b.scatterers, r1.scatterers)
