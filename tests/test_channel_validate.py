"""Issue 11, validation: equal footing of every model on a synthetic link, reciprocity, bootstrap by
link, dual-mobility Doppler of the 3GPP baselines, sampling chosen for the speed."""
import numpy as np
import pytest

from somv2v import C, FC
from somv2v.channel.params import ChannelParams
from somv2v.channel.rtdata import RTDataset
from somv2v.channel.validate import ValidateConfig, bootstrap_se, choose_dt, evaluate_vtd, summarise
from tests.test_channel_cli import _write_dataset


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    root = tmp_path_factory.mktemp("val") / "data"
    _write_dataset(root)
    return RTDataset(root, "high")


def test_both_directions_of_a_link_give_the_same_statistics(synthetic):
    r = evaluate_vtd(synthetic, ChannelParams(), ValidateConfig(windows=1, with_3gpp=False), log=lambda m: None)
    assert synthetic.links == ["A-B", "B-A"]
    for view in ("sub", "one"):
        for m in ("proposed", "proposed_lidar", "random_positions", "no_consistency"):
            t = np.stack(r["views"][view][m]["tacf"])
            np.testing.assert_allclose(t[0], t[1], atol=1e-6)
    # the two directions are one bootstrap cluster, not two samples
    assert r["n_clusters"] == 1 and list(r["cluster"]) == [0, 0]


@pytest.mark.slow
def test_every_model_on_the_same_frames_and_grid(synthetic):
    pytest.importorskip("sionna.phy")
    r = evaluate_vtd(synthetic, ChannelParams(), ValidateConfig(windows=1, with_3gpp=True), log=lambda m: None)
    assert {"3gpp_38901", "3gpp_37885"} <= set(r["models"])
    n_lag = r["lags_s"].size
    for view in ("sub", "one"):
        for m in ["rt"] + r["models"]:
            assert len(r["views"][view][m]["tacf"]) == r["n_pairs"]
            assert all(a.size == n_lag for a in r["views"][view][m]["tacf"])
    s = summarise(r, n_boot=50)
    assert set(s["views"]["sub"]["goals"]["baselines"]) == {"3gpp_38901", "3gpp_37885", "random_positions",
                                                            "no_consistency"}


def test_3gpp_drops_use_dual_mobility_and_are_reciprocal():
    pytest.importorskip("sionna.phy")
    from somv2v.channel.gbsm3gpp import draw_drops
    tx, rx = np.array([-30.0, -2.0, 1.75]), np.array([30.0, 2.0, 1.75])
    v = np.array([12.0, 0.0, 0.0])          # both cars eastbound at 12 m/s
    for model in ("umi", "v2v"):
        (d,) = draw_drops([{"tx_pos": tx, "rx_pos": rx, "los": True}], model, seed=3)
        f = d.fresh().frame(0.0, tx, rx, v, v)
        los, nl = f.kind == 0, f.kind != 0
        assert abs(f.doppler_hz[los][0]) < 1e-6                 # same velocity: no LoS Doppler
        p = np.abs(f.gain[nl]) ** 2
        mu = np.sum(p * f.doppler_hz[nl]) / p.sum()
        spread = np.sqrt(np.sum(p * (f.doppler_hz[nl] - mu) ** 2) / p.sum())
        # with the relative velocity v_R - v_T = 0 every scattered ray had 0 Hz; dual mobility does not
        assert spread > 100
        b = d.fresh(swapped=True).frame(0.0, rx, tx, v, v)
        np.testing.assert_allclose(np.sort(b.doppler_hz), np.sort(f.doppler_hz), atol=1e-6)
        np.testing.assert_allclose(np.sort(b.delay_s), np.sort(f.delay_s), rtol=1e-12)


def test_drop_phase_and_delay_follow_the_doppler_between_frames():
    pytest.importorskip("sionna.phy")
    from somv2v.channel.gbsm3gpp import draw_drops
    tx, rx = np.array([-30.0, -2.0, 1.75]), np.array([30.0, 2.0, 1.75])
    vt, vr = np.array([10.0, 0, 0]), np.array([-10.0, 0, 0])
    (d,) = draw_drops([{"tx_pos": tx, "rx_pos": rx, "los": False}], "umi", seed=1)
    d = d.fresh()
    a = d.frame(0.0, tx, rx, vt, vr)
    b = d.frame(0.1, tx + 0.1 * vt, rx + 0.1 * vr, vt, vr)
    np.testing.assert_allclose(np.angle(b.gain / a.gain), np.angle(np.exp(2j * np.pi * a.doppler_hz * 0.1)), atol=1e-3)
    np.testing.assert_allclose(b.delay_s - a.delay_s, -a.doppler_hz * 0.1 / FC, rtol=1e-6, atol=1e-18)


def test_sampling_is_chosen_for_the_speed():
    lam = C / FC
    assert choose_dt(334.0) == 5e-4                      # Table I speeds: 2 kHz sampling
    fd = (12.0 + 18.0) / lam                             # urban: 2.8 kHz
    dt = choose_dt(fd)
    assert 0.5 / dt >= 1.25 * fd and dt >= 1e-4


def test_bootstrap_is_by_cluster():
    x = np.array([1.0, 1.0, 3.0, 3.0])
    se_pairs = bootstrap_se(x, np.array([0, 0, 1, 1]), n_boot=4000)
    se_naive = bootstrap_se(x, np.arange(4), n_boot=4000)
    assert se_pairs > 1.3 * se_naive                     # duplicated samples do not shrink the error
