"""Issue 11, model side: blocked links, the no-consistency baseline, reciprocity, causality."""
import numpy as np
import pytest

from somv2v import C, FC
from somv2v.channel.api import KIND_GROUND, KIND_LOS, KIND_STATIC, LinkChannel, pair_seed
from somv2v.channel.params import ChannelParams
from tests.test_channel import BOX, scene


def _wall_link():
    """Car1-Car4-like: a building (tall LiDAR cells) between Tx and Rx, no recognised scatterer,
    and a lit facade off to one side."""
    f = np.zeros((3, 80, 80), np.float32)
    f[0, 38:42, 10:70] = 5.0          # wall across the box at x ~ -2..+2 m, 10 m high
    f[1, 38:42, 10:70] = 10.0
    f[0, 55:60, 70:76] = 5.0          # another facade (static surface) at x ~ 15..20, y ~ 15..18
    f[1, 55:60, 70:76] = 12.0
    tx, rx = np.array([-25.0, 0.0, 1.75]), np.array([25.0, 0.0, 1.75])
    return np.zeros((10, 10)), f, tx, rx


def test_blocked_link_without_scatterers_does_not_become_one_ground_path():
    p = ChannelParams(k_factor_db=5.0, theta_blocked=[0.1, 0.7, 0.2])
    dens, f, tx, rx = _wall_link()
    r = LinkChannel(p, seed=4).update(0.0, dens, BOX, f, tx, rx, np.zeros(3), np.zeros(3))
    assert r.summary["los_blocked"] and r.summary["ground_blocked"]
    assert not np.any(r.kind == KIND_LOS) and not np.any(r.kind == KIND_GROUND)
    pw = np.abs(r.gain.astype(complex)) ** 2
    assert pw.sum() > 0 and pw[r.kind == KIND_STATIC].sum() == pytest.approx(pw.sum())
    # the fallback scatterers lie on LiDAR-seen surfaces (the wall or the facade), not in free space
    assert np.count_nonzero(r.kind == KIND_STATIC) >= 1


def test_each_ground_leg_is_tested_against_the_lidar():
    p = ChannelParams(los_blockage=True)
    f = np.zeros((3, 80, 80), np.float32)
    tx, rx = np.array([-25.0, 0.0, 1.75]), np.array([25.0, 0.0, 1.75])
    # a low kerb-like obstacle at x = +10 m (0.9 m high): below the LoS (1.75 m) but above the
    # G -> Rx leg there (the ground point is at x = 0, the leg is at 1.75 * 10/25 = 0.7 m)
    f[0, 50:52, 38:42] = 3.0
    f[1, 50:52, 38:42] = 0.9
    r = LinkChannel(p, seed=1).update(0.0, np.zeros((10, 10)), BOX, f, tx, rx, np.zeros(3), np.zeros(3))
    assert not r.summary["los_blocked"] and r.summary["ground_blocked"]
    assert np.any(r.kind == KIND_LOS) and not np.any(r.kind == KIND_GROUND)
    f2 = f.copy()
    f2[:, 50:52] = 0
    f2[0, 28:30, 38:42], f2[1, 28:30, 38:42] = 3.0, 0.9       # mirrored: on the Tx -> G leg
    r2 = LinkChannel(p, seed=1).update(0.0, np.zeros((10, 10)), BOX, f2, tx, rx, np.zeros(3), np.zeros(3))
    assert r2.summary["ground_blocked"]


def test_no_consistency_redraws_only_the_scatterers():
    p = ChannelParams(los_blockage=False)
    dens, f = scene(seed=3)
    tx, rx = np.array([-20.0, 1.0, 1.7]), np.array([15.0, -2.0, 1.5])
    vt, vr = np.array([10.0, 0, 0]), np.array([-8.0, 0, 0])
    a, b = LinkChannel(p, seed=9, consistent=True), LinkChannel(p, seed=9, consistent=False)
    for n in range(4):
        t = 0.1 * n
        ra = a.update(t, dens, BOX, f, tx + vt * t, rx + vr * t, vt, vr)
        rb = b.update(t, dens, BOX, f, tx + vt * t, rx + vr * t, vt, vr)
        for k in (KIND_LOS, KIND_GROUND):   # deterministic LoS / ground: identical in both
            ga, gb = ra.gain[ra.kind == k], rb.gain[rb.kind == k]
            np.testing.assert_allclose(np.angle(gb * np.conj(ga)), 0.0, atol=1e-5)
        if n:
            # ... while the scatterer draws are redrawn every frame
            assert not np.allclose(b.phase0[: min(len(prev), len(b.phase0))], prev[: min(len(prev), len(b.phase0))])
        prev = b.phase0.copy()


def test_a_to_b_equals_b_to_a():
    p = ChannelParams(los_blockage=True)
    dens, f = scene(n_static_cells=4, n_dyn_cells=3, seed=5)
    ta, tb = np.array([-20.0, 1.0, 1.7]), np.array([15.0, -2.0, 1.5])
    va, vb = np.array([10.0, 0.5, 0]), np.array([-8.0, 0.2, 0])
    s = pair_seed(0, "Car1", "Car2")
    assert s == pair_seed(0, "Car2", "Car1") and s != pair_seed(0, "Car1", "Car3")
    ab, ba = LinkChannel(p, seed=s), LinkChannel(p, seed=s)
    for n in range(5):
        t = 0.1 * n
        r1 = ab.update(t, dens, BOX, f, ta + va * t, tb + vb * t, va, vb)
        r2 = ba.update(t, dens, BOX, f, tb + vb * t, ta + va * t, vb, va)
        o1, o2 = np.lexsort((r1.doppler_hz, r1.delay_s)), np.lexsort((r2.doppler_hz, r2.delay_s))
        np.testing.assert_allclose(r1.delay_s[o1], r2.delay_s[o2], rtol=1e-12)
        np.testing.assert_allclose(r1.doppler_hz[o1], r2.doppler_hz[o2], rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(r1.gain[o1], r2.gain[o2], rtol=1e-4, atol=1e-12)
        assert r1.summary["rms_delay_spread_s"] == pytest.approx(r2.summary["rms_delay_spread_s"], rel=1e-9)
        assert r1.summary["doppler_spread_hz"] == pytest.approx(r2.summary["doppler_spread_hz"], rel=1e-5)


def test_causality_clamp_keeps_phase_and_doppler_consistent():
    """A path clamped to the LoS delay follows the LoS delay, so it must carry the LoS Doppler."""
    p = ChannelParams(los_blockage=False, tau_virtual_mean_s=0.0, theta_gr=0.1, theta_s=0.9, theta_d=0.0)
    dens = np.zeros((10, 10))
    f = np.zeros((3, 80, 80), np.float32)
    # Tx and Rx in the same street; two scatterer clusters, one near each end: Tx -> A ... B -> Rx with
    # zero virtual delay is shorter than the LoS
    for (i, j) in ((2, 5), (7, 5)):
        dens[i, j] = 1.0 / 32.0
        f[0, 8 * i:8 * i + 8, 8 * j:8 * j + 8] = 3.0
        f[1, 8 * i:8 * i + 8, 8 * j:8 * j + 8] = 8.0
    tx, rx = np.array([-22.0, 2.0, 1.7]), np.array([22.0, 2.0, 1.7])
    vt, vr = np.array([9.0, 0, 0]), np.array([-11.0, 0, 0])
    r = LinkChannel(p, seed=2).update(0.0, dens, BOX, f, tx, rx, vt, vr)
    los = np.flatnonzero(r.kind == KIND_LOS)[0]
    clamped = (r.kind == KIND_STATIC) & (np.abs(r.delay_s - r.delay_s[los]) < 1e-15)
    assert clamped.any()
    np.testing.assert_allclose(r.doppler_hz[clamped], r.doppler_hz[los], rtol=1e-6)


def test_live_bank_gives_both_directions_the_same_channel():
    """The live node seeded each direction by its own name: Car1-Car2 and Car2-Car1 had different
    draws (67.9 ns vs 0.1 ns delay spread in the same frame). Seeds are per unordered pair now."""
    from msgs import examples
    from nodes.channel import ChannelBank
    p = ChannelParams(los_blockage=False)
    bank = ChannelBank(p, seed=0)
    for seq in range(3):
        m = examples.scatterer_map("Car1-Car2", seq=seq)
        m.density[:] = 0
        m.density[3:7, 4:6] = 0.05
        m.features[1] = np.where(m.features[1] > 0.5, 8.0, 1.0)   # tall and low LiDAR cells
        r = examples.scatterer_map("Car2-Car1", seq=seq)
        r.density, r.features, r.box = m.density, m.features, m.box
        r.tx_pose, r.rx_pose, r.tx_velocity, r.rx_velocity = m.rx_pose, m.tx_pose, m.rx_velocity, m.tx_velocity
        s1, _ = bank.update(m)
        s2, _ = bank.update(r)
        assert s1.delay_s.size > 3
        for k in ("rms_delay_spread_s", "doppler_spread_hz", "k_factor_db", "path_gain_db"):
            assert s1.summary[k] == pytest.approx(s2.summary[k], rel=1e-5, abs=1e-12)
