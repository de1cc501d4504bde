"""Channel statistics (paper Sec. V): TF-CF, TACF, FCF and DPSD, and the distances used by validation.

The expectation E[.] of the TF-CF  Lambda(t, f; dt, df) = E[H*(t, f) H(t + dt, f + df)] is taken as
the average over the averaging window t' in [t, t + W) and over the band (frequency average for the
TACF, time average for the FCF): one realisation of a deterministic (ray-traced) or
geometry-driven channel has no ensemble, and over 2 GHz the frequency average removes the cross
terms of resolvable paths, so the TACF tends to sum_p P_p exp(j 2 pi f_D,p dt).
"""
from __future__ import annotations

import numpy as np
import scipy.fft as sfft


def tf_cf(H: np.ndarray, n_win_t: int, lags_t: np.ndarray, lags_f: np.ndarray, n_win_f: int | None = None) -> np.ndarray:
    """Lambda[dt, df] = mean_{t' < n_win_t, f' < n_win_f} H*(t', f') H(t'+dt, f'+df) (lags in samples)."""
    nt, nf = H.shape
    n_win_f = nf - int(np.max(lags_f)) if n_win_f is None else n_win_f
    out = np.empty((len(lags_t), len(lags_f)), np.complex128)
    A = H[:n_win_t, :n_win_f].conj()
    for i, k in enumerate(lags_t):
        for j, m in enumerate(lags_f):
            out[i, j] = np.mean(A * H[k:k + n_win_t, m:m + n_win_f])
    return out


def tacf(H: np.ndarray, n_win: int, max_lag: int) -> np.ndarray:
    """TACF Lambda(dt) for dt = 0..max_lag samples (Delta f = 0), complex, not normalised.

    H has at least n_win + max_lag rows; each lag averages n_win time samples and all frequencies."""
    nt, nf = H.shape
    if nt < n_win + max_lag:
        raise ValueError(f"TACF needs {n_win + max_lag} time samples, got {nt}")
    A = H[:n_win]
    n = 1 << int(np.ceil(np.log2(n_win + max_lag + n_win)))
    FA = sfft.fft(A, n, axis=0)
    FB = sfft.fft(H[: n_win + max_lag], n, axis=0)
    r = sfft.ifft(FA.conj() * FB, axis=0)[: max_lag + 1]
    return r.mean(axis=1) / n_win


def fcf(H: np.ndarray, max_lag: int) -> np.ndarray:
    """FCF Lambda(df) for df = 0..max_lag frequency samples (Delta t = 0), averaged over time and f'."""
    nt, nf = H.shape
    n_win = nf - max_lag
    A = H[:, :n_win].conj()
    return np.array([np.mean(A * H[:, m:m + n_win]) for m in range(max_lag + 1)])


def normalise(acf: np.ndarray) -> np.ndarray:
    """|Lambda| / |Lambda(0)|."""
    a0 = np.abs(acf[0])
    return np.abs(acf) / a0 if a0 > 0 else np.zeros(acf.shape)


def dpsd(acf: np.ndarray, dt_s: float, n_fft: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """DPSD = Fourier transform of the TACF (two-sided, Lambda(-dt) = Lambda*(dt)), Bartlett lag window.

    Returns (Doppler axis Hz, PSD normalised to unit sum; negative leakage clipped at 0)."""
    k = acf.size - 1
    two = np.concatenate([np.conj(acf[:0:-1]), acf])
    w = 1.0 - np.abs(np.arange(-k, k + 1)) / (k + 1)
    n = n_fft or 1 << int(np.ceil(np.log2(8 * (2 * k + 1))))
    x = np.zeros(n, np.complex128)
    x[: 2 * k + 1] = two * w
    # put lag 0 at index 0 so the phase is right; spectrum S(f) = sum_l Lambda(l) e^{-j 2 pi f l dt}
    x = np.roll(x, -k)
    S = np.fft.fftshift(np.fft.fft(x).real)         # TACF e^{j 2 pi f0 dt} -> peak at +f0
    f = np.fft.fftshift(np.fft.fftfreq(n, dt_s))
    S = np.clip(S, 0.0, None)
    s = S.sum()
    return f, (S / s if s > 0 else S)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def wasserstein1(f: np.ndarray, p: np.ndarray, q: np.ndarray) -> float:
    """Earth mover's distance (Hz) between two PSDs on the same Doppler axis, each normalised to unit mass."""
    p = p / p.sum() if p.sum() > 0 else p
    q = q / q.sum() if q.sum() > 0 else q
    df = f[1] - f[0]
    return float(np.sum(np.abs(np.cumsum(p) - np.cumsum(q))) * df)


def peak_doppler(f: np.ndarray, S: np.ndarray) -> float:
    """Doppler of the DPSD maximum, refined by a parabola through the three top bins."""
    i = int(np.argmax(S))
    if 0 < i < S.size - 1:
        a, b, c = S[i - 1], S[i], S[i + 1]
        den = a - 2 * b + c
        d = 0.5 * (a - c) / den if den != 0 else 0.0
        return float(f[i] + d * (f[1] - f[0]))
    return float(f[i])
