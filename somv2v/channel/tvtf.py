"""Time-varying transfer function H(t, f) (paper Sec. IV-C) of one frame or a sequence of frames.

A *path set* is anything with ``t_s``, ``delay_s``, ``gain``, ``doppler_hz``, ``kind`` (and
optionally ``vartheta``, ``fc_hz``): a model ``ChannelResult`` or a ray-traced snapshot
(``somv2v.channel.rtdata.RTFrame``). Both go through the same function, so model and ray-tracing
statistics are computed identically.

    H(t, f) = sum_p g_p w_p(f) exp(j 2 pi f_D,p (t - t_s)) exp(-j 2 pi (f - f_c) tau_p(t)),
    tau_p(t) = tau_p - f_D,p (t - t_s) / f_c

with w_p(f) = 1 for the LoS path and (f/f_c)^vartheta otherwise. ``g_p`` is the *baseband*
gain at t_s (carrier phase exp(-j 2 pi f_c tau_p) included, for the ray tracer as for the model).
The delay evolves inside the frame at the rate its Doppler implies (issue 11): at 1.5 m/s a path
moves 0.5 ns per 100 ms frame, one full cycle across a 2 GHz band, so a frozen delay puts a
phase jump into H at every frame boundary that is not in the channel. Combined, path p turns
at f_D,p * f / f_c at frequency f. A sequence of frames is joined by the rectangular window:
frame n holds on [t_n, t_{n+1}).
"""
from __future__ import annotations

import numpy as np

from somv2v import FC


def band(fc_hz: float = FC, bandwidth_hz: float = 2e9, n: int = 256) -> np.ndarray:
    """n absolute frequencies evenly spaced over [fc - B/2, fc + B/2)."""
    return fc_hz - bandwidth_hz / 2 + bandwidth_hz * np.arange(n) / n


def _freq_matrix(ps, freqs_hz):
    fc = float(getattr(ps, "fc_hz", FC))
    vt = float(getattr(ps, "vartheta", 0.0))
    g = np.asarray(ps.gain, np.complex128)
    tau = np.asarray(ps.delay_s, np.float64)
    B = g[:, None] * np.exp(-2j * np.pi * (freqs_hz[None, :] - fc) * tau[:, None])
    if vt != 0.0:
        nlos = np.asarray(ps.kind) != 0
        B[nlos] *= (freqs_hz[None, :] / fc) ** vt
    return B


def tvtf(ps, freqs_hz, t_rel_s) -> np.ndarray:
    """H [len(t_rel), len(freqs)] of one path set at times t_s + t_rel."""
    freqs_hz = np.asarray(freqs_hz, np.float64)
    t_rel_s = np.asarray(t_rel_s, np.float64)
    if len(ps.delay_s) == 0:
        return np.zeros((t_rel_s.size, freqs_hz.size), np.complex128)
    fc = float(getattr(ps, "fc_hz", FC))
    fd = np.asarray(ps.doppler_hz, np.float64)
    B = _freq_matrix(ps, freqs_hz)                                   # [P, F]
    # path p turns at nu = f_D f / fc at frequency f: exp(j 2 pi f_D t) times the in-frame delay
    # drift exp(j 2 pi f_D t (f - fc)/fc)
    nu = fd[None, :] * (freqs_hz / fc)[:, None]                      # [F, P]
    n = t_rel_s.size
    step = np.diff(t_rel_s)
    if n >= 16 and np.allclose(step, step[0], rtol=0, atol=1e-12):
        # uniform times t = t0 + (k1*n2 + k2)*dt: exp(j 2 pi nu t) = e(t0) e(k1 n2 dt) e(k2 dt), so
        # H[k, f] = sum_p ... is one batched matrix product per frequency ((n1 + n2) exps, not n)
        dt = float(step[0])
        n2 = int(np.ceil(np.sqrt(n)))
        n1 = -(-n // n2)
        w = 2j * np.pi * nu
        C = np.exp(w * t_rel_s[0]) * B.T                             # [F, P]
        P1 = np.exp(w[:, None, :] * (np.arange(n1) * n2 * dt)[None, :, None]) * C[:, None, :]   # [F, n1, P]
        P2 = np.exp(w[:, :, None] * (np.arange(n2) * dt)[None, None, :])                         # [F, P, n2]
        Hf = np.matmul(P1, P2).reshape(freqs_hz.size, n1 * n2)[:, :n]                           # [F, n]
        return Hf.T
    E = np.exp(2j * np.pi * t_rel_s[:, None, None] * nu[None, :, :])  # [T, F, P]
    return np.einsum("tfp,pf->tf", E, B)


def tvtf_series(frames, t_abs_s, freqs_hz) -> np.ndarray:
    """H [len(t), len(freqs)] over a sequence of path sets (sorted by t_s), rectangular window per frame."""
    t_abs_s = np.asarray(t_abs_s, np.float64)
    starts = np.array([f.t_s for f in frames])
    which = np.searchsorted(starts, t_abs_s, side="right") - 1
    H = np.zeros((t_abs_s.size, np.asarray(freqs_hz).size), np.complex128)
    for n in np.unique(which):
        if n < 0:
            continue
        sel = which == n
        H[sel] = tvtf(frames[n], freqs_hz, t_abs_s[sel] - frames[n].t_s)
    return H
