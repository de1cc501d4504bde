"""Reproduce issue 11's findings on the reference (items 1 and 2) and show the corrected numbers.

    PYTHONPATH=. python benchmarks/channel_reference_check.py --data data/tableI --vtd high --link Car1-Car2

1. Carrier phase: between consecutive snapshots, the phase change of the RT LoS gain as stored
   before (Sionna's passband ``a``) and now (baseband ``a*exp(-j 2 pi fc tau)``), next to fc*dtau;
   the RT |TACF| at 50 / 100 ms of one link with either convention, old estimator (2 GHz band,
   delay frozen per frame) and new (200 MHz sub-band, delay drifting with the Doppler).
2. Estimator: one LoS path closing at 1.5 m/s: |TACF| at 50 ms exact over 2 GHz, as the old
   estimator computed it (delay frozen per frame), and at a single frequency.
"""
from __future__ import annotations

import argparse

import numpy as np

from somv2v import C, FC
from somv2v.channel import stats
from somv2v.channel.rtdata import RTDataset, RTFrame
from somv2v.channel.tvtf import band, tvtf_series


def frozen_tvtf_series(frames, t_abs, freqs):
    """The pre-issue-11 H(t, f): delay frozen inside each frame (reproduces the old estimator)."""
    H = np.zeros((t_abs.size, freqs.size), np.complex128)
    starts = np.array([f.t_s for f in frames])
    which = np.searchsorted(starts, t_abs, side="right") - 1
    for n in np.unique(which):
        sel = which == n
        f = frames[n]
        E = np.exp(2j * np.pi * (t_abs[sel] - f.t_s)[:, None] * np.asarray(f.doppler_hz, float)[None, :])
        B = np.asarray(f.gain, complex)[:, None] * np.exp(-2j * np.pi * (freqs[None, :] - FC) * f.delay_s[:, None])
        H[sel] = E @ B
    return H


def tacf_at(H, dt, lags_s, w_s=0.5, max_lag_s=0.1):
    n_win, max_lag = int(round(w_s / dt)), int(round(max_lag_s / dt))
    a = stats.normalise(stats.tacf(H, n_win, max_lag))
    return [float(a[int(round(x / dt))]) for x in lags_s]


def passband(fr: RTFrame) -> RTFrame:
    """The same frame with the carrier term removed (what the dataset stored before issue 11)."""
    g = np.asarray(fr.gain, complex) * np.exp(2j * np.pi * np.mod(FC * fr.delay_s, 1.0))
    return RTFrame(fr.t_s, fr.delay_s, g.astype(np.complex64), fr.doppler_hz, fr.kind, fr.vertices, fr.bounce_kind)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data")
    ap.add_argument("--vtd", default="high")
    ap.add_argument("--link", default="Car1-Car2")
    ap.add_argument("--start", type=int, default=None, help="first snapshot of the window (default: first test run)")
    a = ap.parse_args()
    ds = RTDataset(a.data, a.vtd)
    li = ds.links.index(a.link)
    snaps = ds.snapshots_in("test") if a.start is None else list(range(a.start, a.start + 7))
    w = snaps[:7]
    frames = [ds.link(s, li).rt for s in w]
    print(f"{a.data}/{a.vtd} {a.link}, snapshots {w[0]}..{w[-1]}")
    print("1. LoS phase change between snapshots (rad) and fc*dtau (cycles):")
    for f0, f1 in zip(frames[:3], frames[1:4]):
        l0, l1 = np.flatnonzero(f0.kind == 0), np.flatnonzero(f1.kind == 0)
        if not (l0.size and l1.size):
            print("   LoS blocked")
            continue
        g0, g1 = passband(f0).gain[l0[0]], passband(f1).gain[l1[0]]
        b0, b1 = f0.gain[l0[0]], f1.gain[l1[0]]
        dtau = f1.delay_s[l1[0]] - f0.delay_s[l0[0]]
        print(f"   passband a: {np.angle(g1 / g0):+.3f} rad   baseband: {np.angle(b1 / b0):+.3f} rad   "
              f"fc*dtau = {FC * dtau:+.2f} cycles (-2 pi frac = {np.angle(np.exp(-2j * np.pi * FC * dtau)):+.3f} rad)")
    t = frames[0].t_s + np.arange(1200) * 5e-4
    wide, sub = band(FC, 2e9, 128), band(FC, 200e6, 16)
    for name, fr in (("passband (old)", [passband(f) for f in frames]), ("baseband (new)", frames)):
        old = tacf_at(frozen_tvtf_series(fr, t, wide), 5e-4, (0.05, 0.1))
        new = tacf_at(tvtf_series(fr, t, sub), 5e-4, (0.05, 0.1))
        print(f"   RT |TACF| 50/100 ms, {name}: old estimator {old[0]:.2f}/{old[1]:.2f}, "
              f"new estimator {new[0]:.2f}/{new[1]:.2f}")
    print("2. One LoS path closing at 1.5 m/s, |TACF| at 50 ms:")
    fd = FC * 1.5 / C
    los = [RTFrame(0.1 * n, np.array([1e-7 - 1.5 * 0.1 * n / C]),
                   np.array([np.exp(-2j * np.pi * FC * (1e-7 - 1.5 * 0.1 * n / C))], np.complex64), np.array([fd]),
                   np.zeros(1, np.uint8), np.zeros((1, 0, 3)), np.zeros((1, 0), np.uint8)) for n in range(8)]
    t = np.arange(1200) * 5e-4
    exact = abs(np.mean(np.exp(2j * np.pi * wide * fd * 0.05 / FC)))
    print(f"   exact over 2 GHz {exact:.3f}; old estimator {tacf_at(frozen_tvtf_series(los, t, wide), 5e-4, (0.05,))[0]:.3f}; "
          f"new estimator {tacf_at(tvtf_series(los, t, wide), 5e-4, (0.05,))[0]:.3f}; "
          f"single frequency {tacf_at(tvtf_series(los, t, np.array([FC])), 5e-4, (0.05,))[0]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
