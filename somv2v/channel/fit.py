"""Fitting the channel parameters from the ray-traced dataset (training split only).

Per VTD, over the link-snapshots of the training split (``manifest["split"] == 0``):

* Ricean factor K: linear mean over link-snapshots *with* a LoS path of P_LoS / P_rest (a mean of
  dB values is biased low), stored in dB; the LoS-blocked fraction is recorded.
* Theta_GR, Theta_s, Theta_d: mean over link-snapshots of each class's share of the non-LoS power
  (they sum to 1 by construction).
  K and Theta use the *stored* paths (the 128 strongest), the same basis as the reference the
  validation compares with (issue 11: on all paths the weak diffuse tail gave the dynamic class
  ~3x the share it has in the reference).
* chi, nu, sigma_rho (static / dynamic): ln P_k = -chi*tau_k - nu - rho_k ln(10)/10 fitted by least
  squares on the stored paths of each class, with P_k relative to the link's total received power;
  chi is the within-link slope (link fixed effects, so links of different length do not bias it),
  nu the pooled intercept, sigma_rho the residual standard deviation in dB.
* virtual-link delay mean: tau' = tau - (|v_first - Tx| + |Rx - v_last|)/c over the stored
  two-bounce static/dynamic paths whose first and last interaction points differ (the part of the
  path between first and last bounce, which the model abstracts as the virtual link); the
  exponential MLE is the sample mean.
* path gain: G_dB = A - 10 n log10(d) by least squares on the total received power.
* vartheta: the dataset is ray traced at one frequency, so (f/fc)^vartheta is not identifiable from
  it; ``fit_vartheta`` in fit_vartheta.py fits it from Sionna RT solved at several frequencies when
  those results are supplied, otherwise vartheta stays 0 and the JSON says so.
"""
from __future__ import annotations

import math

import numpy as np

from somv2v import C

from .params import ChannelParams
from .rtdata import RTDataset

LN10_10 = math.log(10.0) / 10.0


def _class_regression(samples):
    """samples: list of (tau array, ln P array) per link. Returns chi, nu, sigma_rho_db, n."""
    samples = [(t, y) for t, y in samples if t.size >= 2]
    if not samples:
        return None
    # within-link slope
    num = den = 0.0
    for t, y in samples:
        tc = t - t.mean()
        num += float(np.dot(tc, y - y.mean()))
        den += float(np.dot(tc, tc))
    slope = num / den if den > 0 else 0.0
    chi = -slope
    tt = np.concatenate([t for t, _ in samples])
    yy = np.concatenate([y for _, y in samples])
    nu = -float(np.mean(yy + chi * tt))
    resid = []
    for t, y in samples:
        r = y - (-chi * t)
        resid.append(r - r.mean())          # link-level offset removed: rho is the per-path spread
    r = np.concatenate(resid)
    sigma_db = float(np.std(r) / LN10_10)
    return chi, nu, sigma_db, int(tt.size)


def _mean_k_db(k_db: np.ndarray) -> float:
    """dB of the linear mean of K (not the mean of dB values, which biases K low)."""
    return float(10 * np.log10(np.mean(10 ** (np.asarray(k_db, np.float64) / 10))))


def fit_vtd(ds: RTDataset, max_snapshots: int = 400, split: str = "train") -> tuple[ChannelParams, dict]:
    snaps = ds.snapshots_in(split)
    if not snaps:
        from .errors import ChannelDatasetError
        raise ChannelDatasetError(f"{ds.dir}: no snapshots of the {split!r} split yet")
    if len(snaps) > max_snapshots:
        snaps = [snaps[i] for i in np.linspace(0, len(snaps) - 1, max_snapshots).astype(int)]
    k_dist, thetas_blk = [], []
    k_db, blocked, thetas, pl_d, pl_g, pl_los = [], 0, [], [], [], []
    per_class = {2: [], 3: []}
    tau_v = []
    n_scat = []
    dens_all = []
    speeds = []
    for s in snaps:
        for li in range(len(ds.links)):
            ls = ds.link(s, li)
            lp_all = ls.link_power
            rt = ls.rt
            p_st = np.abs(rt.gain.astype(np.complex128)) ** 2
            lp = np.bincount(rt.kind.astype(np.int64), weights=p_st, minlength=4)[:4]   # stored-path basis
            rest = lp[1:].sum()
            tot = lp_all.sum()
            d = float(np.linalg.norm(ls.rx_pos - ls.tx_pos))
            if tot > 0:
                pl_d.append(d)
                pl_g.append(10 * np.log10(tot))
                pl_los.append(lp[0] > 0)
            if lp[0] > 0 and rest > 0:
                k_db.append(10 * np.log10(lp[0] / rest))
                k_dist.append(d)
                thetas.append(lp[1:] / rest)
            elif lp[0] <= 0:
                blocked += 1
                if rest > 0:
                    thetas_blk.append(lp[1:] / rest)
            p = p_st
            for c in (2, 3):
                m = (rt.kind == c) & (p > 0)
                if np.count_nonzero(m) >= 2 and tot > 0:
                    per_class[c].append((rt.delay_s[m], np.log(p[m] / tot)))
            if rt.vertices.size and rt.bounce_kind.shape[1] >= 2:
                nb = (rt.bounce_kind > 0).sum(1)
                m = ((rt.kind == 2) | (rt.kind == 3)) & (nb >= 2)
                if np.any(m):
                    v0 = rt.vertices[m, 0].astype(np.float64)
                    v1 = rt.vertices[m, 1].astype(np.float64)
                    geo = (np.linalg.norm(v0 - ls.tx_pos, axis=1) + np.linalg.norm(ls.rx_pos - v1, axis=1)) / C
                    tv = rt.delay_s[m] - geo
                    tau_v.append(np.clip(tv, 0.0, None))
            area = (ls.box[2] - ls.box[0]) * (ls.box[3] - ls.box[1]) / 100.0
            cnt = np.rint(ls.density * area)
            n_scat.append(cnt.sum())
            dens_all.append(ls.density)
            speeds += [np.linalg.norm(ls.tx_vel), np.linalg.norm(ls.rx_vel)]
    info: dict = {"split": split, "snapshots_used": len(snaps), "link_snapshots": len(snaps) * len(ds.links)}
    p = ChannelParams()
    if k_db:
        p.k_factor_db = _mean_k_db(np.asarray(k_db))
        info["k_factor_db_std"] = float(np.std(k_db))
        info["k_factor_db_mean_of_db"] = float(np.mean(k_db))
    info["los_blocked_fraction"] = blocked / max(1, len(snaps) * len(ds.links))
    if thetas:
        th = np.mean(np.stack(thetas), axis=0)
        th = th / th.sum()
        p.theta_gr, p.theta_s, p.theta_d = (float(x) for x in th)
        # distance tables (Upsilon(t), Theta(t) through D_tcv(t)): bins with >= 20 LoS link-snapshots
        kd, dd, tt = np.asarray(k_db), np.asarray(k_dist), np.stack(thetas)
        edges = np.array([0, 10, 20, 30, 40, 50, 60, 80, 100, 130, 1e9])
        cen, kt, tht = [], [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = (dd >= lo) & (dd < hi)
            if np.count_nonzero(m) >= 20:
                cen.append(float(np.mean(dd[m])))
                kt.append(_mean_k_db(kd[m]))
                t3 = tt[m].mean(axis=0)
                tht.append([float(x) for x in t3 / t3.sum()])
        if len(cen) >= 2:
            p.dist_table_m, p.k_factor_db_table, p.theta_table = cen, kt, tht
    if thetas_blk:
        tb = np.mean(np.stack(thetas_blk), axis=0)
        p.theta_blocked = [float(x) for x in tb / tb.sum()]
    for c, (chi_n, nu_n, sig_n) in ((2, ("chi_s", "nu_s", "sigma_rho_s_db")), (3, ("chi_d", "nu_d", "sigma_rho_d_db"))):
        r = _class_regression(per_class[c])
        if r is not None:
            chi, nu, sig, n = r
            setattr(p, chi_n, float(max(chi, 0.0)))
            setattr(p, nu_n, float(nu))
            setattr(p, sig_n, float(sig))
            info[f"paths_class{c}"] = n
            info[f"chi_raw_class{c}"] = float(chi)
    if tau_v:
        tv = np.concatenate(tau_v)
        p.tau_virtual_mean_s = float(tv.mean())
        info["virtual_delay_samples"] = int(tv.size)
    pl_los_a = np.asarray(pl_los, bool)
    pd_, pg_ = np.asarray(pl_d), np.asarray(pl_g)
    x = -10 * np.log10(np.maximum(pd_, 1.0))
    if np.count_nonzero(pl_los_a) >= 2:
        A = np.stack([np.ones_like(x), x], 1)[pl_los_a]
        coef, *_ = np.linalg.lstsq(A, pg_[pl_los_a], rcond=None)
        p.pl_intercept_db, p.pl_exponent = float(coef[0]), float(coef[1])
        info["pl_rmse_db_los"] = float(np.sqrt(np.mean((A @ coef - pg_[pl_los_a]) ** 2)))
    if np.count_nonzero(~pl_los_a) >= 1:
        # blocked links span a narrow distance range here: same exponent, own offset (the blockage loss)
        p.pl_nlos_exponent = p.pl_exponent
        r = pg_[~pl_los_a] - p.pl_exponent * x[~pl_los_a]
        p.pl_nlos_intercept_db = float(r.mean())
        info["pl_rmse_db_nlos"] = float(r.std())
    info["mean_scatterers_per_link"] = float(np.mean(n_scat)) if n_scat else 0.0
    info["mean_speed_mps"] = float(np.mean(speeds)) if speeds else 0.0
    if speeds:
        # gate of the LiDAR blob tracker: 3x the fastest antenna vehicle of the training data, >= 3 m/s
        p.v_track_max_mps = float(max(3.0, 3.0 * np.max(speeds)))
    p.extra = {"mean_scatterers_per_link": info["mean_scatterers_per_link"]}
    p.fitted = True
    p.source = f"{ds.dir} ({split} split, {len(snaps)} snapshots x {len(ds.links)} links)"
    p.validate()
    diag = {"info": info, "k_db": np.asarray(k_db), "per_class": per_class,
            "tau_v": np.concatenate(tau_v) if tau_v else np.zeros(0), "pl": (np.asarray(pl_d), np.asarray(pl_g), pl_los_a)}
    return p, diag


def plot_fit(p: ChannelParams, diag: dict, path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(10, 7.5))
    for c, name, chi, nu, col in ((2, "static", p.chi_s, p.nu_s, "C0"), (3, "dynamic", p.chi_d, p.nu_d, "C3")):
        s = diag["per_class"][c]
        if s:
            t = np.concatenate([a for a, _ in s])
            y = np.concatenate([b for _, b in s]) / LN10_10
            sel = np.random.default_rng(0).permutation(t.size)[:4000]
            ax[0, 0].scatter(t[sel] * 1e9, y[sel], s=2, alpha=0.3, color=col, label=f"RT {name}")
            tg = np.linspace(t.min(), t.max(), 50)
            ax[0, 0].plot(tg * 1e9, (-chi * tg - nu) / LN10_10, color=col, lw=2,
                          label=f"fit chi={chi:.3g}/s nu={nu:.2f}")
    ax[0, 0].set_xlabel("delay (ns)"); ax[0, 0].set_ylabel("path power / link power (dB)")
    ax[0, 0].legend(fontsize=7); ax[0, 0].set_title("P = exp(-chi tau - nu) 10^(-rho/10)")
    kd = diag["k_db"]
    if kd.size:
        ax[0, 1].hist(kd, bins=40, color="C2")
        ax[0, 1].axvline(p.k_factor_db, color="k", label=f"mean {p.k_factor_db:.2f} dB")
        ax[0, 1].legend(fontsize=8)
    ax[0, 1].set_xlabel("Ricean K (dB)"); ax[0, 1].set_title(
        f"K; Theta GR/s/d = {p.theta_gr:.2f}/{p.theta_s:.2f}/{p.theta_d:.2f}")
    tv = diag["tau_v"]
    if tv.size:
        ax[1, 0].hist(tv * 1e9, bins=50, density=True, color="C1", alpha=0.7, label="RT two-bounce")
        x = np.linspace(0, np.percentile(tv * 1e9, 99), 100)
        m = p.tau_virtual_mean_s * 1e9
        if m > 0:
            ax[1, 0].plot(x, np.exp(-x / m) / m, "k", label=f"Exp(mean {m:.2f} ns)")
        ax[1, 0].legend(fontsize=8)
    ax[1, 0].set_xlabel("virtual-link delay (ns)")
    d, g, los = diag["pl"]
    if d.size:
        ax[1, 1].scatter(d[los], g[los], s=2, alpha=0.3, color="C0", label="RT, LoS")
        ax[1, 1].scatter(d[~los], g[~los], s=2, alpha=0.3, color="C3", label="RT, LoS blocked")
        dd = np.linspace(max(d.min(), 1), d.max(), 50)
        ax[1, 1].plot(dd, p.pl_intercept_db - 10 * p.pl_exponent * np.log10(dd), "C0",
                      label=f"{p.pl_intercept_db:.1f} - 10*{p.pl_exponent:.2f} log10 d")
        ax[1, 1].plot(dd, p.pl_nlos_intercept_db - 10 * p.pl_nlos_exponent * np.log10(dd), "C3",
                      label=f"{p.pl_nlos_intercept_db:.1f} - 10*{p.pl_nlos_exponent:.2f} log10 d")
        ax[1, 1].legend(fontsize=7)
    ax[1, 1].set_xlabel("distance (m)"); ax[1, 1].set_ylabel("total path gain (dB)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
