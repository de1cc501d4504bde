"""Tests of the channel model core: closed forms, statistics, consistency, seeds, input errors."""
import numpy as np
import pytest

from somv2v import C, FC
from somv2v.channel import stats
from somv2v.channel.api import KIND_DYNAMIC, KIND_GROUND, KIND_LOS, KIND_STATIC, LinkChannel
from somv2v.channel.cir import component_weights
from somv2v.channel.dbscan import dbscan
from somv2v.channel.errors import ChannelInputError
from somv2v.channel.params import ChannelParams
from somv2v.channel.tvtf import band, tvtf, tvtf_series
from somv2v.errors import SomError

LAM = C / FC
BOX = (-40.0, -20.0, 40.0, 20.0)


def scene(n_static_cells=3, n_dyn_cells=2, seed=0):
    """A density map with some static (tall) and dynamic (low) cells and matching feature maps."""
    rng = np.random.default_rng(seed)
    dens = np.zeros((10, 10))
    f = np.zeros((3, 80, 80), np.float32)
    cells = rng.permutation(100)[: n_static_cells + n_dyn_cells]
    area = 8.0 * 4.0
    for k, c in enumerate(cells):
        i, j = divmod(int(c), 10)
        dens[i, j] = rng.integers(2, 6) / area
        f[0, 8 * i:8 * i + 8, 8 * j:8 * j + 8] = 3.0
        f[1, 8 * i:8 * i + 8, 8 * j:8 * j + 8] = 8.0 if k < n_static_cells else 1.2
    return dens, f


def test_los_closed_form():
    p = ChannelParams(k_factor_db=3.0, los_blockage=False)
    link = LinkChannel(p, seed=3)
    tx, rx = np.array([-20.0, 1.0, 1.7]), np.array([15.0, -2.0, 1.5])
    vt, vr = np.array([12.0, 0.5, 0.0]), np.array([-7.0, 3.0, 0.0])
    r = link.update(0.0, np.zeros((10, 10)), BOX, np.zeros((3, 80, 80)), tx, rx, vt, vr)
    i = int(np.flatnonzero(r.kind == KIND_LOS)[0])
    d = rx - tx
    dist = np.linalg.norm(d)
    assert r.delay_s[i] == pytest.approx(dist / C, rel=1e-12)
    assert r.doppler_hz[i] == pytest.approx(np.dot(d, vt - vr) / (LAM * dist), rel=1e-5)
    phase = np.mod(link._los_phase0 - 2 * np.pi * FC * dist / C, 2 * np.pi)
    assert np.angle(r.gain[i]) == pytest.approx(np.angle(np.exp(1j * phase)), abs=1e-5)
    # LoS power K/(K+1) of the large-scale path gain
    g = 10 ** ((p.pl_intercept_db - 10 * p.pl_exponent * np.log10(dist)) / 10)
    k = 10 ** 0.3
    assert abs(r.gain[i]) ** 2 == pytest.approx(g * k / (k + 1), rel=1e-5)
    assert r.summary["distance_m"] == pytest.approx(dist)
    # ground reflection: image-method delay
    j = int(np.flatnonzero(r.kind == KIND_GROUND)[0])
    img = np.array([rx[0], rx[1], -rx[2]])
    assert r.delay_s[j] == pytest.approx(np.linalg.norm(img - tx) / C, rel=1e-12)


def test_doppler_of_single_moving_scatterer_from_dpsd():
    v = np.array([-14.0, -6.0, 0.0])
    p = ChannelParams(k_factor_db=-300.0, theta_gr=0.0, theta_s=0.0, theta_d=1.0, v_dyn_default=tuple(v),
                      los_blockage=False, sigma_rho_d_db=0.0)
    dens = np.zeros((10, 10))
    f = np.zeros((3, 80, 80), np.float32)
    dens[6, 7] = 1.0 / 32.0        # one scatterer in cell (6, 7): 8 m x 4 m
    f[0, 48:56, 56:64] = 2.0
    f[1, 48:56, 56:64] = 1.0       # low: a car -> dynamic
    tx, rx = np.array([-25.0, -3.0, 1.6]), np.array([20.0, 2.0, 1.6])
    link = LinkChannel(p, seed=11)
    r = link.update(0.0, dens, BOX, f, tx, rx, np.zeros(3), np.zeros(3))
    assert (r.kind == KIND_DYNAMIC).sum() == 1
    s = r.scatterers[0].astype(np.float64)
    expected = (np.dot(s - tx, -v) / np.linalg.norm(s - tx) + np.dot(s - rx, -v) / np.linalg.norm(s - rx)) / LAM
    dt = 1e-4
    n_win, max_lag = 2000, 500
    H = tvtf(r, band(n=32), np.arange(n_win + max_lag) * dt)
    fd, S = stats.dpsd(stats.tacf(H, n_win, max_lag), dt)
    got = stats.peak_doppler(fd, S)
    assert abs(expected) > 300
    assert got == pytest.approx(expected, rel=0.05)


class _OnePath:
    def __init__(self, tau, g, fd):
        self.t_s = 0.0
        self.delay_s = np.array([tau])
        self.gain = np.array([g], np.complex64)
        self.doppler_hz = np.array([fd])
        self.kind = np.array([KIND_LOS], np.uint8)


def test_tf_cf_single_path_is_analytic():
    tau, g, fd = 123.4e-9, 0.3 - 0.2j, 417.0
    ps = _OnePath(tau, g, fd)
    dt = 2e-4
    freqs = band(n=64)
    df = freqs[1] - freqs[0]
    H = tvtf(ps, freqs, np.arange(300) * dt)
    lags_t, lags_f = np.array([0, 5, 17, 40]), np.array([0, 1, 3, 9])
    L = stats.tf_cf(H, 200, lags_t, lags_f)
    P = abs(np.complex64(g)) ** 2
    # the path turns at fd * f / fc (its delay drifts inside the frame, issue 11):
    # Lambda = P e^{-j 2 pi df tau} mean_{t', f'} e^{j 2 pi fd ((f'+df)(t'+dt) - f' t') / fc}
    from somv2v import FC

    def ana_at(lt, lf, n_t, f_set):
        t1 = np.arange(n_t) * dt
        ff = f_set[:, None]
        ph = fd * ((ff + lf * df) * (t1[None, :] + lt * dt) - ff * t1[None, :]) / FC
        return P * np.exp(-2j * np.pi * lf * df * tau) * np.mean(np.exp(2j * np.pi * ph))

    n_wf = freqs.size - int(lags_f.max())
    ana = np.array([[ana_at(lt, lf, 200, freqs[:n_wf]) for lf in lags_f] for lt in lags_t])
    np.testing.assert_allclose(L, ana, rtol=1e-5, atol=1e-9)
    # TACF and FCF are its Delta f = 0 and Delta t = 0 cuts (over their own averaging sets)
    tac = np.array([ana_at(lt, 0, 200, freqs) for lt in lags_t])
    np.testing.assert_allclose(stats.tacf(H, 200, 40)[lags_t], tac, rtol=1e-5, atol=1e-9)
    fc_ = np.array([ana_at(0, lf, 300, freqs[:freqs.size - 9]) for lf in lags_f])
    np.testing.assert_allclose(stats.fcf(H, 9)[lags_f], fc_, rtol=1e-5, atol=1e-9)


def test_power_ratios_sum_to_one():
    p = ChannelParams(theta_gr=0.3, theta_s=0.5, theta_d=0.4, k_factor_db=4.0, los_blockage=False)
    assert sum(p.thetas()) == pytest.approx(1.0)
    for present in ([True, True, True], [True, False, True], [True, True, False], [True, False, False]):
        w = component_weights(p.k_factor, p.thetas(), present)
        assert w.sum() == pytest.approx(1.0)
    dens, f = scene()
    link = LinkChannel(p, seed=5)
    r = link.update(0.0, dens, BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [10, 0, 0], [-10, 0, 0])
    pw = np.abs(r.gain.astype(np.complex128)) ** 2
    by = np.array([pw[r.kind == k].sum() for k in (KIND_LOS, KIND_GROUND, KIND_STATIC, KIND_DYNAMIC)]) / pw.sum()
    k = p.k_factor
    th = np.array(p.thetas())
    np.testing.assert_allclose(by, np.concatenate([[k / (k + 1)], th / (k + 1)]), rtol=1e-4)
    assert r.summary["k_factor_db"] == pytest.approx(4.0, abs=1e-3)


def _adjacent_corr(consistent, seed=1, n=12, step=0.001):
    p = ChannelParams(k_factor_db=-10.0, los_blockage=False)     # NLoS-dominated: scatterers decide
    dens, f = scene(4, 2, seed=2)
    link = LinkChannel(p, seed=seed, consistent=consistent)
    freqs = band(n=256)
    Hs = []
    for k in range(n):
        r = link.update(0.1 * k, dens, BOX, f, [-30 + step * k, 0, 1.7], [30, 0, 1.7], [step / 0.1, 0, 0], [0, 0, 0])
        Hs.append(tvtf(r, freqs, [0.0])[0])
    c = [abs(np.vdot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)) for a, b in zip(Hs[:-1], Hs[1:])]
    return float(np.mean(c))


def test_consistency_raises_adjacent_frame_correlation():
    on = np.mean([_adjacent_corr(True, s) for s in range(3)])
    off = np.mean([_adjacent_corr(False, s) for s in range(3)])
    # Tx moves 1 mm per frame (0.09 wavelength): the channel itself barely changes
    assert on > 0.85
    assert on > off + 0.3
    # nothing moves: a consistent channel repeats itself exactly
    assert _adjacent_corr(True, 0, n=4, step=0.0) > 0.9999


def test_persisting_scatterers_keep_their_draws():
    dens, f = scene()
    link = LinkChannel(ChannelParams(), seed=4)
    link.update(0.0, dens, BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [0, 0, 0], [0, 0, 0])
    ids0, ph0, pos0 = link.ids.copy(), link.phase0.copy(), link.pos.copy()
    link.update(0.1, dens, BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [0, 0, 0], [0, 0, 0])
    np.testing.assert_array_equal(link.ids, ids0)
    np.testing.assert_array_equal(link.phase0, ph0)
    np.testing.assert_allclose(link.pos, pos0)
    # halve one cell's count: deaths there, everything else persists
    d2 = dens.copy()
    i, j = np.argwhere(dens > 0)[0]
    d2[i, j] = 0.0
    link.update(0.2, d2, BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [0, 0, 0], [0, 0, 0])
    assert set(link.ids) < set(ids0)


def test_fixed_seed_identical_channel():
    dens, f = scene()
    args = (dens, BOX, f, [-30, 0, 1.7], [30, 0, 1.7], [10, 0, 0], [-10, 0, 0])
    ra = [LinkChannel(ChannelParams(), seed=9).update(0.0, *args) for _ in range(2)]
    np.testing.assert_array_equal(ra[0].delay_s, ra[1].delay_s)
    np.testing.assert_array_equal(ra[0].gain, ra[1].gain)
    np.testing.assert_array_equal(ra[0].doppler_hz, ra[1].doppler_hz)
    np.testing.assert_array_equal(ra[0].kind, ra[1].kind)
    rb = LinkChannel(ChannelParams(), seed=10).update(0.0, *args)
    assert not np.array_equal(rb.gain, ra[0].gain)


@pytest.mark.parametrize("bad, words", [
    (np.full((10, 10), np.nan), "NaN"),
    (np.zeros((8, 10)), "shape"),
    (np.zeros((10, 10, 1)), "shape"),
    (-np.ones((10, 10)), "negative"),
])
def test_bad_density_rejected(bad, words):
    link = LinkChannel(ChannelParams(), seed=0)
    with pytest.raises(ChannelInputError, match=words) as ei:
        link.update(0.0, bad, BOX, np.zeros((3, 80, 80)), [0, 0, 1], [10, 0, 1], [0, 0, 0], [0, 0, 0])
    assert isinstance(ei.value, SomError)


def test_bad_box_and_features_rejected():
    link = LinkChannel(ChannelParams(), seed=0)
    z = np.zeros((10, 10))
    with pytest.raises(ChannelInputError, match="box"):
        link.update(0.0, z, (1, 0, 0, 1), np.zeros((3, 80, 80)), [0, 0, 1], [10, 0, 1], [0, 0, 0], [0, 0, 0])
    with pytest.raises(ChannelInputError, match="feature"):
        link.update(0.0, z, BOX, np.zeros((3, 40, 40)), [0, 0, 1], [10, 0, 1], [0, 0, 0], [0, 0, 0])
    with pytest.raises(ChannelInputError, match="tx_pos"):
        link.update(0.0, z, BOX, np.zeros((3, 80, 80)), [0, np.nan, 1], [10, 0, 1], [0, 0, 0], [0, 0, 0])


def test_dbscan_matches_scikit_learn():
    from sklearn.cluster import DBSCAN
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(c, 0.6, (15, 2)) for c in ([0, 0], [8, 1], [3, 9])] + [rng.uniform(-10, 20, (6, 2))])
    ours = dbscan(pts, 1.5, 3)
    ref = DBSCAN(eps=1.5, min_samples=3).fit_predict(pts)
    assert np.array_equal(ours < 0, ref < 0)
    # same partition up to label names
    pairs = {(a, b) for a, b in zip(ours[ours >= 0], ref[ref >= 0])}
    assert len(pairs) == len(set(ours[ours >= 0])) == len(set(ref[ref >= 0]))


def test_los_blockage_from_lidar():
    f = np.zeros((3, 80, 80), np.float32)
    p = ChannelParams()
    tx, rx = [-30, 0, 1.7], [30, 0, 1.7]
    r = LinkChannel(p, seed=0).update(0.0, np.zeros((10, 10)), BOX, f, tx, rx, [0, 0, 0], [0, 0, 0])
    assert (r.kind == KIND_LOS).sum() == 1
    f[0, 38:42, 38:42] = 5.0
    f[1, 38:42, 38:42] = 1.2     # a car between them: lower than the antennas, no blockage
    r = LinkChannel(p, seed=0).update(0.0, np.zeros((10, 10)), BOX, f, tx, rx, [0, 0, 0], [0, 0, 0])
    assert (r.kind == KIND_LOS).sum() == 1
    f[1, 38:42, 38:42] = 6.0     # a building: LoS dies
    r = LinkChannel(p, seed=0).update(0.0, np.zeros((10, 10)), BOX, f, tx, rx, [0, 0, 0], [0, 0, 0])
    assert (r.kind == KIND_LOS).sum() == 0
    assert r.summary["los_blocked"]


def test_series_uses_rectangular_window():
    a, b = _OnePath(10e-9, 1.0, 0.0), _OnePath(20e-9, 0.5, 0.0)
    b.t_s = 0.1
    H = tvtf_series([a, b], np.array([0.05, 0.1, 0.15]), np.array([FC]))
    np.testing.assert_allclose(np.abs(H[:, 0]), [1.0, 0.5, 0.5], rtol=1e-6)


def test_tracker_recovers_blob_velocity():
    from somv2v.channel.clusters import BlobTracker
    tr = BlobTracker(h_th=1.5, v_max=20.0)
    box = (0.0, 0.0, 80.0, 80.0)          # 1 m feature cells
    v = np.array([4.0, -2.0])
    for k in range(12):
        f = np.zeros((3, 80, 80), np.float32)
        c = np.array([20.0, 50.0]) + v * 0.1 * k
        i0, j0 = int(c[0]), int(c[1])
        f[0, i0:i0 + 4, j0:j0 + 2] = 1.0
        f[1, i0:i0 + 4, j0:j0 + 2] = 1.3
        f[0, 60:64, 10:14] = 1.0           # a parked car
        f[1, 60:64, 10:14] = 1.2
        tr.update(0.1 * k, f, box)
    vel = tr.velocity_at(np.array([[20.0 + 4 * 1.1 + 2, 50.0 - 2 * 1.1 + 1], [62.0, 12.0]]), 5.0, (9.0, 9.0, 0.0))
    np.testing.assert_allclose(vel[0, :2], v, atol=0.5)
    np.testing.assert_allclose(vel[1, :2], 0.0, atol=0.1)
    # far from any track: the fallback parameter
    assert tuple(tr.velocity_at(np.array([[5.0, 5.0]]), 5.0, (9.0, 9.0, 0.0))[0]) == (9.0, 9.0, 0.0)


def test_a_tracked_velocity_is_never_over_the_gate_speed():
    """A channel review (31st session): a parked car's blob growing by one feature cell a frame (coming out of
    occlusion) was tracked at 6.25 m/s with a 4.5 m/s gate, 75 m/s on a 1.2 km box's 15 m cells."""
    from somv2v.channel.clusters import BlobTracker
    for cell, v_max in ((1.25, 4.5), (15.0, 4.5), (1.25, 40.0)):
        tr = BlobTracker(h_th=1.5, v_max=v_max)
        box = (0.0, 0.0, 80 * cell, 80 * cell)
        for k in range(10):
            f = np.zeros((3, 80, 80), np.float32)
            f[0, 30:33 + k, 40:42] = 1.0      # one end still, the other a cell further each frame
            f[1, 30:33 + k, 40:42] = 1.2
            tr.update(0.1 * k, f, box)
        sp = np.hypot(*tr.velocities[tr.tracked].T)
        assert tr.tracked.any() and (sp <= v_max + 1e-9).all(), (cell, v_max, sp)
        assert tr.velocities[tr.tracked][0, 0] > 0 and abs(tr.velocities[tr.tracked][0, 1]) < 1e-9   # direction kept
        if v_max == 40.0:   # under the gate speed nothing is changed: half a cell a frame, 6.25 m/s
            np.testing.assert_allclose(sp, 6.25, atol=1e-9)


@pytest.mark.parametrize("min_samples", [1, 2, 4])
def test_dbscan_matches_scikit_learn_small_min_samples(min_samples):
    from sklearn.cluster import DBSCAN
    rng = np.random.default_rng(min_samples)
    pts = rng.uniform(0, 60, (45, 2))
    ours = dbscan(pts, 6.0, min_samples)
    ref = DBSCAN(eps=6.0, min_samples=min_samples).fit_predict(pts)
    assert np.array_equal(ours < 0, ref < 0)
    pairs = {(a, b) for a, b in zip(ours[ours >= 0], ref[ref >= 0])}
    assert len(pairs) == len(set(ours[ours >= 0])) == len(set(ref[ref >= 0]))


def test_scalar_interp_equals_numpy_interp():
    from somv2v.channel.params import interp
    rng = np.random.default_rng(0)
    for _ in range(5000):
        n = int(rng.integers(2, 12))
        xp = sorted(rng.uniform(0, 200, n).tolist())
        fp = rng.normal(0, 10, n).tolist()
        x = float(xp[rng.integers(0, n)]) if rng.random() < 0.1 else float(rng.uniform(-10, 210))
        assert interp(x, xp, fp) == float(np.interp(x, xp, fp))
