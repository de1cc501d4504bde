"""Path geometry of the CIR (paper Sec. IV-B): LoS, ground reflection, NLoS via twin clusters.

Conventions: a path's complex gain at the frame instant is ``sqrt(P) * exp(j*phase)`` with
``phase = varrho_0 - 2*pi*fc*tau`` (baseband convention; the paper writes ``+2*pi*d/lambda``, whose
sign contradicts its own Doppler ``<D, v_T - v_R>/(lambda*|D|)``: with ``-`` the phase change from
frame to frame agrees with the Doppler integral, see docs/channel.md). Inside a frame the phase
advances by ``2*pi*f_D*(t - t_frame)``.
"""
from __future__ import annotations

import math

import numpy as np

from somv2v import C

KIND_LOS, KIND_GROUND, KIND_STATIC, KIND_DYNAMIC = 0, 1, 2, 3
TWO_PI = 2.0 * np.pi


def _unit_dot(d, v):
    """<d, v>/|d| row-wise, and |d|."""
    n = np.sqrt((d * d).sum(axis=-1))
    return (d * v).sum(axis=-1) / np.maximum(n, 1e-9), n


def _sdot(d, v):
    """Scalar <d, v>/|d| and |d| for 3-vectors given as sequences (plain floats: cheaper than numpy)."""
    n = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return (d[0] * v[0] + d[1] * v[1] + d[2] * v[2]) / max(n, 1e-9), n


def los(tx, rx, vt, vr, lam):
    """(delay s, Doppler Hz, distance m) of the LoS path."""
    tx, rx, vt, vr = (list(map(float, x)) for x in (tx, rx, vt, vr))
    d = [rx[0] - tx[0], rx[1] - tx[1], rx[2] - tx[2]]
    proj, dist = _sdot(d, [vt[0] - vr[0], vt[1] - vr[1], vt[2] - vr[2]])
    return dist / C, proj / lam, dist


def ground(tx, rx, vt, vr, lam):
    """(delay, Doppler, reflection point) of the specular ground reflection on z = 0."""
    tx, rx, vt, vr = (list(map(float, x)) for x in (tx, rx, vt, vr))
    zt, zr = max(tx[2], 1e-3), max(rx[2], 1e-3)
    s = zt / (zt + zr)
    g = [tx[0] + (rx[0] - tx[0]) * s, tx[1] + (rx[1] - tx[1]) * s, 0.0]
    ft, lt = _sdot([g[0] - tx[0], g[1] - tx[1], -tx[2]], vt)
    fr, lr = _sdot([g[0] - rx[0], g[1] - rx[1], -rx[2]], vr)
    return (lt + lr) / C, (ft + fr) / lam, np.array(g)


def nlos(tx, rx, vt, vr, p_first, p_last, v_first, v_last, tau_v, lam):
    """Delays and Dopplers of paths Tx -> p_first ~virtual link tau_v~ p_last -> Rx.

    Doppler f^T + f^R with f^{T/R} = <D^{T/R}, v^{T/R} - v_scatterer>/(lambda |D^{T/R}|),
    D^{T/R} = scatterer - Tx/Rx (paper eqs. for static and dynamic clusters; v = 0 for static)."""
    ft, dt = _unit_dot(p_first - tx, vt - v_first)
    fr, dr = _unit_dot(p_last - rx, vr - v_last)
    return (dt + dr) / C + tau_v, (ft + fr) / lam


def nlos_power(tau, rho_db, chi, nu):
    """P = exp(-chi*tau - nu) * 10^(-rho/10) (Sec. IV-A)."""
    return np.exp(-chi * tau - nu) * 10.0 ** (-rho_db / 10.0)


def component_weights(k_lin, thetas, present):
    """Powers of (LoS, GR, static, dynamic) summing to 1: K/(K+1) and Theta_x/(K+1).

    A component with no path this frame (``present`` False) hands its share to the present
    non-LoS components in proportion to their Theta, so the non-LoS power stays 1/(K+1)."""
    th = np.array(thetas, dtype=np.float64) * np.asarray(present, dtype=np.float64)
    s = th.sum()
    if s <= 0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    th = th / s
    return np.concatenate([[k_lin / (k_lin + 1.0)], th / (k_lin + 1.0)])


def path_phase(phase0, tau, fc):
    return np.mod(phase0 - TWO_PI * np.mod(fc * tau, 1.0), TWO_PI)
