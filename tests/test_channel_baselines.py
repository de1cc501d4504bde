"""Baselines of the validation: random scatterer positions, and TR 38.901 UMi through Sionna (slow, optional)."""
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


@pytest.mark.slow
def test_tr38901_umi_drop_through_sionna():
    pytest.importorskip("sionna.phy")
    from somv2v.channel.baselines import tr38901_paths
    g = {"tx_pos": np.array([-30.0, 0, 1.75]), "rx_pos": np.array([30.0, 0, 1.75]), "tx_vel": np.array([10.0, 0, 0]),
         "rx_vel": np.array([-5.0, 0, 0]), "los": True, "t0": 0.0}
    (sp,) = tr38901_paths([g], n_t=64, dt=5e-4, seed=1)
    assert sp.a.shape[1] == 64 and sp.a.shape[0] == sp.tau.size >= 2
    H = sp.tvtf(band(n=16), 64)
    assert H.shape == (64, 16) and np.isfinite(H).all() and np.abs(H).max() > 0
