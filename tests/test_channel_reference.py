"""Issue 11: the validation's reference and estimator (carrier phase, in-frame delay drift, sub-band
statistics) against closed forms."""

import numpy as np
import pytest

from somv2v import C, FC
from somv2v.channel import stats
from somv2v.channel.rtdata import RTFrame
from somv2v.channel.tvtf import band, tvtf_series


def _moving_los(v_mps, n_frames=8, frame_s=0.1, tau0=100e-9):
    """One LoS path closing at v_mps: baseband gain exp(-j 2 pi fc tau_n), Doppler fc v / c."""
    fd = FC * v_mps / C
    out = []
    for n in range(n_frames):
        t = n * frame_s
        tau = tau0 - v_mps * t / C
        out.append(RTFrame(t_s=t, delay_s=np.array([tau]), gain=np.array([np.exp(-2j * np.pi * FC * tau)], np.complex64),
                           doppler_hz=np.array([fd]), kind=np.zeros(1, np.uint8), vertices=np.zeros((1, 0, 3)),
                           bounce_kind=np.zeros((1, 0), np.uint8)))
    return out, fd


def _band_tacf(frames, freqs, dt=5e-4, w_s=0.5, lag_s=0.1):
    n_win, max_lag = int(round(w_s / dt)), int(round(lag_s / dt))
    H = tvtf_series(frames, np.arange(n_win + max_lag) * dt, freqs)
    return stats.normalise(stats.tacf(H, n_win, max_lag))


def test_one_moving_path_tacf_matches_closed_form_over_the_band():
    frames, fd = _moving_los(1.5)
    freqs = band(FC, 2e9, 256)
    a = _band_tacf(frames, freqs)
    lag = 0.05
    # exact: |mean_k exp(j 2 pi f_k f_D lag / fc)| over the 256 discrete frequencies
    want = abs(np.mean(np.exp(2j * np.pi * freqs * fd * lag / FC)))
    assert want == pytest.approx(0.636, abs=0.01)          # the number (sinc(B f_D lag / fc))
    assert a[int(round(lag / 5e-4))] == pytest.approx(want, abs=0.005)


def test_one_moving_path_tacf_is_one_at_a_single_frequency():
    frames, _ = _moving_los(1.5)
    a = _band_tacf(frames, np.array([FC]))
    assert np.all(a > 0.999)


def test_band_phase_is_continuous_across_frame_boundaries():
    frames, _ = _moving_los(15.0)   # urban speed: 5 ns per frame
    freqs = band(FC, 2e9, 16)
    dt = 1e-4
    t = np.arange(3000) * dt
    H = tvtf_series(frames, t, freqs)
    # one path: |H(t+dt)/H(t)| = 1 and the per-step phase is the same at every step (no jumps)
    step = np.angle(H[1:] / H[:-1])
    assert np.ptp(step, axis=0).max() < 1e-6


def test_a_legacy_passband_shard_is_converted_on_load(tmp_path):
    """A shard without ``gain_convention`` (Sionna's ``a`` as it was stored) is read as baseband."""
    from somv2v.world.relabel import convert_gains, shard_gain_convention
    tau = np.array([100e-9, 123.4567e-9])
    a = np.array([1 + 0j, 0.5j], np.complex64)
    z = {"path_gain": a, "path_delay": tau}
    assert shard_gain_convention(z) == "passband"
    out = convert_gains(z, FC)
    assert shard_gain_convention(out) == "baseband"
    np.testing.assert_allclose(out["path_gain"], a * np.exp(-2j * np.pi * FC * tau), rtol=0, atol=1e-5)
    assert convert_gains(out, FC) is out            # idempotent
