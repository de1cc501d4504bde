"""Verification against ray tracing (paper Sec. VI-B, VI-C): Figs. 11-14 and the error table.

Evaluation windows are runs of consecutive snapshots of the *held-out* split (``test`` by default;
the parameters were fitted on ``train``). A window has ``warmup`` frames (the model's velocity
tracker and scatterer state settle) and then the frames covering the averaging window W plus the
largest lag. For every window and link, the ray tracer and every model (proposed, LiDAR placement,
TR 38.901 UMi, TR 37.885 V2V, random positions, no consistency) give one path set per frame at the
same instants; all go through the same ``tvtf_series`` and ``stats`` on the same grid (issue 11):

* TACF: Lambda(dt) = mean over t' in [t0, t0+W) and over a 200 MHz sub-band at fc (view "sub") or
  at fc alone (view "one") of H*(t', f) H(t'+dt, f); |TACF| normalised by Lambda(0); error = RMSE
  of |TACF| over lags 0..50 ms; also |TACF| at 20 ms.
* DPSD: Fourier transform of the TACF over lags +-100 ms (Bartlett lag window), normalised to unit
  mass; error = Wasserstein-1 (earth mover's) distance in Hz; also its RMS Doppler spread.
* The time step is chosen for the speed (Nyquist >= 1.25 x the largest Doppler).
Means with bootstrap standard errors over unordered link pairs (both directions share their seed
and inputs, so they are one sample); paired differences to the proposed model likewise.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from somv2v import C, FC

from . import stats
from .api import LinkChannel, pair_seed
from .baselines import RandomPositionsChannel
from .gbsm3gpp import draw_drops
from .errors import ChannelDatasetError
from .params import ChannelParams
from .rtdata import RTDataset, contiguous_runs
from .tvtf import band, tvtf_series

MODELS = ("proposed", "proposed_lidar", "3gpp_38901", "3gpp_37885", "random_positions", "no_consistency")
BASELINES = ("3gpp_38901", "3gpp_37885", "random_positions", "no_consistency")
LABELS = {"rt": "ray tracing", "proposed": "proposed", "proposed_lidar": "proposed, LiDAR placement",
          "3gpp_38901": "3GPP TR 38.901 UMi", "3gpp_37885": "3GPP TR 37.885 V2V",
          "random_positions": "random scatterer positions", "no_consistency": "no time consistency"}
METRICS = ("rmse", "w1", "tacf20", "dspread", "npaths")
VIEWS = ("sub", "one")          # sub-band (200 MHz at fc) and single frequency (fc)
_DT_CHOICES = (5e-4, 2.5e-4, 2e-4, 1e-4, 5e-5, 2.5e-5)


@dataclass
class ValidateConfig:
    split: str = "test"
    windows: int = 6            # evaluation windows per VTD (each with all links)
    warmup: int = 2             # frames before the window
    averaging_s: float = 0.5    # W
    max_lag_s: float = 0.1
    rmse_lag_s: float = 0.05
    tacf_lag_s: float = 0.02    # |TACF| reported at this lag
    dt_s: float | None = None   # None: chosen for the speed (Nyquist >= 1.25 x the largest Doppler)
    subband_hz: float = 200e6   # statistics per sub-band (issue 11: over 2 GHz the frame-boundary
    n_freq: int = 16            # delay jumps and path cross-terms dominate), and at f_c alone
    seed: int = 0
    with_3gpp: bool = True
    bootstrap: int = 2000


def choose_dt(max_doppler_hz: float) -> float:
    """The coarsest sampling step whose Nyquist frequency is >= 1.25 x the largest Doppler."""
    for dt in _DT_CHOICES:
        if 0.5 / dt >= 1.25 * max_doppler_hz:
            return dt
    return _DT_CHOICES[-1]


def pick_windows(ds: RTDataset, cfg: ValidateConfig) -> list[list[int]]:
    frame_s = 1.0 / ds.rate_hz
    n_frames = cfg.warmup + int(math.ceil((cfg.averaging_s + cfg.max_lag_s) / frame_s - 1e-9)) + 1
    cands = []
    for run in contiguous_runs(ds.snapshots_in(cfg.split)):
        for s in range(0, len(run) - n_frames + 1, n_frames):
            cands.append(run[s:s + n_frames])
    if not cands:
        raise ChannelDatasetError(
            f"{ds.dir}: no run of {n_frames} consecutive {cfg.split!r} snapshots yet "
            f"({len(ds.snapshots)} snapshots present); validation never uses the fitting (train) split")
    if len(cands) > cfg.windows:
        cands = [cands[i] for i in np.linspace(0, len(cands) - 1, cfg.windows).round().astype(int)]
    return cands


def _ends(name: str) -> tuple[str, str]:
    a, _, b = name.partition("-")
    return a, b


def _window_seed(vtd, first_snap, base):
    return zlib.crc32(f"{vtd}/{first_snap}/{base}".encode())


def rms_doppler_spread(f: np.ndarray, S: np.ndarray) -> float:
    mu = float(np.dot(f, S))
    return math.sqrt(max(float(np.dot(S, (f - mu) ** 2)), 0.0))


def _stats_of(H, n_win, max_lag, dt):
    """Normalised |TACF|, Doppler axis and unit-mass DPSD of one H (averaged over its frequencies)."""
    acf = stats.tacf(H, n_win, max_lag)
    fd, S = stats.dpsd(acf, dt)
    return stats.normalise(acf), fd, S


def evaluate_vtd(ds: RTDataset, params: ChannelParams, cfg: ValidateConfig, log=print) -> dict:
    """All models and the ray tracer on the same frames, time grid and estimator, per window-link."""
    wins = pick_windows(ds, cfg)
    names = list(ds.links)
    pairs = [(w, li) for w in wins for li in range(len(names))]
    p_lidar = ChannelParams.from_dict({**params.to_dict(), "placement": "lidar"})
    lam = C / FC
    max_fd = 0.0
    store = []
    geoms = {}
    for wi, (w, li) in enumerate(pairs):
        tx_n, rx_n = _ends(names[li])
        seed = pair_seed(_window_seed(ds.vtd, w[0], cfg.seed), tx_n, rx_n)   # per unordered pair
        chans = {"proposed": LinkChannel(params, seed=seed, consistent=True),
                 "proposed_lidar": LinkChannel(p_lidar, seed=seed, consistent=True),
                 "no_consistency": LinkChannel(params, seed=seed, consistent=False),
                 "random_positions": RandomPositionsChannel(params, seed=seed, consistent=True)}
        frames = {m: [] for m in chans}
        rt_frames, inputs = [], []
        los_first = True
        for k, s in enumerate(w):
            ls = ds.link(s, li)
            for m, ch in chans.items():
                r = ch.update(ls.t_s, ls.density, ls.box, ls.features, ls.tx_pos, ls.rx_pos, ls.tx_vel, ls.rx_vel)
                if k >= cfg.warmup:
                    frames[m].append(r)
                    if m == "proposed" and k == cfg.warmup:
                        los_first = not r.summary.get("los_blocked", False)
            if k >= cfg.warmup:
                rt_frames.append(ls.rt)
                inputs.append((ls.t_s, ls.tx_pos, ls.rx_pos, ls.tx_vel, ls.rx_vel))
                if ls.rt.doppler_hz.size:
                    max_fd = max(max_fd, float(np.abs(ls.rt.doppler_hz).max()))
                max_fd = max(max_fd, (np.linalg.norm(ls.tx_vel) + np.linalg.norm(ls.rx_vel)) / lam)
        lo, hi = sorted((tx_n, rx_n))
        key = (w[0], lo, hi)
        if tx_n == lo or key not in geoms:     # the drop is drawn in the canonical direction lo -> hi
            t0, tp, rp = inputs[0][:3]
            geoms[key] = {"tx_pos": tp if tx_n == lo else rp, "rx_pos": rp if tx_n == lo else tp, "los": los_first}
        store.append({"frames": frames, "rt": rt_frames, "inputs": inputs, "key": key, "swapped": tx_n != lo})
    dt = cfg.dt_s if cfg.dt_s else choose_dt(max_fd)
    if max_fd > 0.5 / dt:
        log(f"warning: Doppler up to {max_fd:.0f} Hz exceeds the Nyquist limit {0.5 / dt:.0f} Hz")
    log(f"sampling: dt = {dt * 1e3:.3g} ms (largest Doppler {max_fd:.0f} Hz, Nyquist {0.5 / dt:.0f} Hz)")
    models = list(MODELS)
    keys = sorted(geoms)
    if cfg.with_3gpp:
        try:
            for m, kind in (("3gpp_38901", "umi"), ("3gpp_37885", "v2v")):
                drops = draw_drops([geoms[k] for k in keys], kind, seed=cfg.seed + zlib.crc32(ds.vtd.encode()) % 1000)
                by_key = dict(zip(keys, drops))
                for st in store:
                    d = by_key[st["key"]].fresh(swapped=st["swapped"])
                    st["frames"][m] = [d.frame(t, tp, rp, vt, vr) for t, tp, rp, vt, vr in st["inputs"]]
        except ImportError as exc:
            log(f"3GPP baselines skipped: {exc}")
    models = [m for m in models if all(m in st["frames"] for st in store)]
    freqs = band(FC, cfg.subband_hz, cfg.n_freq)
    i_fc = int(np.argmin(np.abs(freqs - FC)))
    n_win = int(round(cfg.averaging_s / dt))
    max_lag = int(round(cfg.max_lag_s / dt))
    n_rmse = int(round(cfg.rmse_lag_s / dt))
    k20 = int(round(cfg.tacf_lag_s / dt))
    n_t = n_win + max_lag
    res = {v: {m: {"tacf": [], "dpsd": [], **{x: [] for x in METRICS}} for m in ["rt"] + models} for v in VIEWS}
    for st in store:
        t0 = st["rt"][0].t_s
        tg = t0 + np.arange(n_t) * dt
        Hs = {"rt": tvtf_series(st["rt"], tg, freqs)}
        npaths = {"rt": float(np.mean([f.delay_s.size for f in st["rt"]]))}
        for m in models:
            Hs[m] = tvtf_series(st["frames"][m], tg, freqs)
            npaths[m] = float(np.mean([f.delay_s.size for f in st["frames"][m]]))
        for v in VIEWS:
            out = {}
            for m, H in Hs.items():
                a, fd, S = _stats_of(H if v == "sub" else H[:, i_fc:i_fc + 1], n_win, max_lag, dt)
                out[m] = (a, S)
            ra, rS = out["rt"]
            for m, (a, S) in out.items():
                r = res[v][m]
                r["tacf"].append(a)
                r["dpsd"].append(S)
                r["tacf20"].append(float(a[k20]))
                r["dspread"].append(rms_doppler_spread(fd, S))
                r["npaths"].append(npaths[m])
                r["rmse"].append(stats.rmse(a[: n_rmse + 1], ra[: n_rmse + 1]) if m != "rt" else 0.0)
                r["w1"].append(stats.wasserstein1(fd, S, rS) if m != "rt" else 0.0)
    streets = ds.manifest.get("streets") or ["?"] * len(names)
    # bootstrap clusters = unordered link pairs (both directions, all windows): the directions share
    # their inputs, and the windows of one pair follow each other within a few seconds
    links_u = sorted({st["key"][1:] for st in store})
    clusters = {k: i for i, k in enumerate(links_u)}
    return {"views": res, "models": models, "street": [streets[li] for _, li in pairs],
            "cluster": np.array([clusters[st["key"][1:]] for st in store]), "n_clusters": len(links_u),
            "lags_s": np.arange(max_lag + 1) * dt, "doppler_hz": fd, "dt_s": dt, "windows": wins,
            "n_pairs": len(pairs), "n_rmse": n_rmse, "subband_hz": cfg.subband_hz, "n_freq": cfg.n_freq,
            "first_window_inputs": [[ds.link(s, li) for s in wins[0]] for li in range(len(names))]}


def bootstrap_se(x: np.ndarray, cluster: np.ndarray, n_boot: int = 2000, seed: int = 0) -> float:
    """Standard error of mean(x) by resampling whole clusters (unordered link pairs): the two
    directions of a link see the same inputs, so they are one sample, not two (issue 11)."""
    x = np.asarray(x, np.float64)
    ids = np.unique(cluster)
    if ids.size < 2:
        return float("nan")
    sums = np.bincount(np.searchsorted(ids, cluster), weights=x, minlength=ids.size)
    cnts = np.bincount(np.searchsorted(ids, cluster), minlength=ids.size).astype(np.float64)
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, ids.size, (n_boot, ids.size))
    means = sums[pick].sum(1) / cnts[pick].sum(1)
    return float(means.std(ddof=1))


def summarise(r: dict, n_boot: int = 2000) -> dict:
    """Per view and model: mean and bootstrap SE of every metric, the paired difference to the
    proposed model, and the goals of issue 11 (|TACF|@20 ms within 0.05 of RT, RMS Doppler spread
    within 10 %)."""
    cl = r["cluster"]
    out = {"n_window_links": r["n_pairs"], "n_clusters": r["n_clusters"], "dt_s": r["dt_s"],
           "subband_hz": r["subband_hz"], "n_freq": r["n_freq"], "views": {}}
    for v in VIEWS:
        vv = r["views"][v]
        rt20, rtds = float(np.mean(vv["rt"]["tacf20"])), float(np.mean(vv["rt"]["dspread"]))
        doc = {}
        for m in ["rt"] + r["models"]:
            d = {}
            for x in METRICS:
                a = np.asarray(vv[m][x])
                d[x] = float(a.mean())
                d[x + "_se"] = bootstrap_se(a, cl, n_boot)
            if m != "rt":
                d["tacf20_minus_rt"] = d["tacf20"] - rt20
                d["dspread_rel_rt"] = d["dspread"] / rtds - 1 if rtds > 0 else float("nan")
                d["goal_tacf20"] = abs(d["tacf20_minus_rt"]) <= 0.05
                d["goal_dspread"] = abs(d["dspread_rel_rt"]) <= 0.10
                if m != "proposed":
                    for x in ("rmse", "w1"):
                        diff = np.asarray(vv[m][x]) - np.asarray(vv["proposed"][x])
                        d[f"d_{x}"] = float(diff.mean())
                        d[f"d_{x}_se"] = bootstrap_se(diff, cl, n_boot)
            doc[m] = d
        base = [m for m in BASELINES if m in r["models"]]
        prop = doc["proposed"]
        doc["goals"] = {
            "lowest_rmse": all(doc[m]["rmse"] > prop["rmse"] for m in base),
            "lowest_w1": all(doc[m]["w1"] > prop["w1"] for m in base),
            "rmse_beyond_se": all(doc[m]["d_rmse"] > doc[m]["d_rmse_se"] for m in base),
            "w1_beyond_se": all(doc[m]["d_w1"] > doc[m]["d_w1_se"] for m in base),
            "tacf20_within_0.05": prop["goal_tacf20"], "dspread_within_10pct": prop["goal_dspread"],
            "baselines": base}
        out["views"][v] = doc
    return out


def fcf_bands(link_inputs, params: ChannelParams, warmup: int, bands_hz=(27e9, 28e9, 29e9), seeds: int = 16,
              half_width_hz=100e6, max_sep_hz=100e6, step_hz=2e6, dt=5e-3, n_t=20):
    """Normalised |FCF| per band (Fig. 11) of the proposed model.

    Lambda(f_b; df) = E[H*(t, f') H(t, f'+df)], E = ensemble over ``seeds`` model realisations (the
    random draws), the first 100 ms of the window, and f' in [f_b - 100 MHz, f_b + 100 MHz];
    normalised per link, then averaged over the links (``link_inputs``: per link, its LinkSnapshots)."""
    n_sep = int(round(max_sep_hz / step_hz))
    grids = {fb: np.arange(fb - half_width_hz, fb + half_width_hz + max_sep_hz + step_hz / 2, step_hz) for fb in bands_hz}
    acc = {fb: [] for fb in bands_hz}
    for li, snaps in enumerate(link_inputs):
        per_band = {fb: 0.0 for fb in bands_hz}
        for sd in range(seeds):
            ch = LinkChannel(params, seed=1000 * li + sd, consistent=True)
            frames = []
            for k, ls in enumerate(snaps[:warmup + 1]):
                r = ch.update(ls.t_s, ls.density, ls.box, ls.features, ls.tx_pos, ls.rx_pos, ls.tx_vel, ls.rx_vel)
            frames.append(r)
            for fb, f in grids.items():
                H = tvtf_series(frames, frames[0].t_s + np.arange(n_t) * dt, f)
                per_band[fb] = per_band[fb] + stats.fcf(H, n_sep)
        for fb in bands_hz:
            acc[fb].append(stats.normalise(per_band[fb]))
    return np.arange(n_sep + 1) * step_hz, {fb: np.mean(acc[fb], axis=0) for fb in bands_hz}


def make_figures(all_res: dict, params: dict, outdir: Path, cfg: ValidateConfig, fcf: bool = True) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    outdir.mkdir(parents=True, exist_ok=True)
    paths = []
    sets = list(all_res)
    if fcf:
        # Fig. 11: FCF per band, proposed model, first data set, first window
        v = sets[0]
        df, fc_ = fcf_bands(all_res[v]["first_window_inputs"], params[v], cfg.warmup)
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for fb, c in fc_.items():
            ax.plot(df / 1e6, c, label=f"{fb / 1e9:.0f} GHz")
        ax.set_xlabel("frequency separation (MHz)"); ax.set_ylabel("|FCF| (normalised)")
        ax.set_title(f"Fig. 11: FCF per band, proposed, {v}, mean of "
                     f"{len(all_res[v]['first_window_inputs'])} links x 16 seeds (vartheta={params[v].vartheta:.3g})", fontsize=8)
        ax.legend(); ax.grid(alpha=0.3)
        paths.append(outdir / "fig11_fcf_bands.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    # Fig. 12: proposed TACF per data set at two instants (first and last window, mean over links)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for k, v in enumerate(sets):
        r = all_res[v]
        L = len(r["windows"])
        nl = r["n_pairs"] // L
        A = np.stack(r["views"]["sub"]["proposed"]["tacf"]).reshape(L, nl, -1).mean(axis=1)
        R = np.stack(r["views"]["sub"]["rt"]["tacf"]).reshape(L, nl, -1).mean(axis=1)
        t_a, t_b = r["windows"][0][cfg.warmup], r["windows"][-1][cfg.warmup]
        lag = r["lags_s"] * 1e3
        ax.plot(lag, A[0], color=f"C{k}", label=f"{v}, proposed, snapshot {t_a}")
        ax.plot(lag, A[-1], color=f"C{k}", ls="--", label=f"{v}, proposed, snapshot {t_b}")
        ax.plot(lag, R[0], color=f"C{k}", ls=":", lw=2, label=f"{v}, RT, snapshot {t_a}")
    ax.set_xlabel("time separation (ms)"); ax.set_ylabel("|TACF| (normalised)")
    ax.set_title(f"Fig. 12: TACF ({cfg.subband_hz / 1e6:.0f} MHz at fc) at two instants", fontsize=9)
    ax.legend(fontsize=6); ax.grid(alpha=0.3)
    paths.append(outdir / "fig12_tacf_vtd.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    # Fig. 13: DPSD proposed vs RT per data set (mean over window-links)
    fig, axs = plt.subplots(1, len(sets), figsize=(5 * len(sets), 4), squeeze=False)
    for ax, v in zip(axs[0], sets):
        r = all_res[v]
        f = r["doppler_hz"]
        mean_rt = np.mean(r["views"]["sub"]["rt"]["dpsd"], axis=0)
        cum = np.cumsum(mean_rt) / max(mean_rt.sum(), 1e-300)    # the range holding 99.5 % of the RT mass
        lim = 1.15 * max(abs(f[np.searchsorted(cum, 0.0025)]), abs(f[min(np.searchsorted(cum, 0.9975), f.size - 1)]), 50.0)
        sel = np.abs(f) <= lim
        for m, ls_, c in (("rt", "-", "k"), ("proposed", "-", "C0"), ("3gpp_38901", "--", "C1"), ("3gpp_37885", "--", "C2")):
            if m in r["views"]["sub"] and r["views"]["sub"][m]["dpsd"]:
                ax.plot(f[sel], np.mean(r["views"]["sub"][m]["dpsd"], axis=0)[sel], color=c, ls=ls_, label=LABELS[m])
        ax.set_title(f"{v} (dt {r['dt_s'] * 1e3:.3g} ms)", fontsize=9)
        ax.set_xlabel("Doppler frequency (Hz)"); ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("DPSD (unit mass)"); axs[0][0].legend(fontsize=7)
    fig.suptitle("Fig. 13: DPSD, ray tracing vs proposed vs 3GPP", fontsize=10)
    paths.append(outdir / "fig13_dpsd_vs_rt.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    # Fig. 14: TACF of RT, proposed and baselines, per data set, sub-band and single frequency
    fig, axs = plt.subplots(2, len(sets), figsize=(4.8 * len(sets), 7.5), squeeze=False)
    for j, v in enumerate(sets):
        r = all_res[v]
        lag = r["lags_s"] * 1e3
        for i, view in enumerate(VIEWS):
            ax = axs[i][j]
            vv = r["views"][view]
            ax.plot(lag, np.mean(vv["rt"]["tacf"], axis=0), "k", lw=2.5, label=LABELS["rt"])
            for m in r["models"]:
                ax.plot(lag, np.mean(vv[m]["tacf"], axis=0), label=LABELS[m])
            ax.axvline(cfg.rmse_lag_s * 1e3, color="grey", ls=":", lw=1)
            what = f"{r['subband_hz'] / 1e6:.0f} MHz sub-band" if view == "sub" else "single frequency fc"
            ax.set_title(f"{v}: {what} ({r['n_pairs']} window-links)", fontsize=9)
            ax.set_xlabel("time separation (ms)"); ax.grid(alpha=0.3)
            ax.set_ylim(0, 1.02)
    axs[0][0].set_ylabel("|TACF| (normalised)"); axs[1][0].set_ylabel("|TACF| (normalised)")
    axs[0][0].legend(fontsize=6)
    # one set is one column (4.8 in): the title in one line ran off both edges
    fig.suptitle("Fig. 14: TACF, ray tracing vs proposed vs baselines" + ("\n" if len(sets) < 2 else " ")
                 + "(same frames, grid and estimator)", fontsize=10)
    paths.append(outdir / "fig14_tacf_baselines.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    return paths


def error_table(summaries: dict, view: str = "sub") -> str:
    """Per data set and model: mean (bootstrap SE by window x unordered link) of TACF RMSE, DPSD W1,
    |TACF| at 20 ms, RMS Doppler spread and paths per link; the paired differences to the proposed
    model; RT on the first line of each block."""
    hdr = (f"{'set':<14} {'model':<27} {'RMSE|TACF|':>16} {'W1 DPSD Hz':>15} {'|TACF|@20ms':>12} "
           f"{'RMS DS Hz':>10} {'paths':>7} {'dRMSE vs prop':>17} {'dW1 vs prop':>15}")
    lines = [hdr]
    for v, s in summaries.items():
        doc = s["views"][view]
        for m in ["rt"] + [k for k in MODELS if k in doc]:
            d = doc[m]
            if m == "rt":
                lines.append(f"{v:<14} {LABELS[m]:<27} {'-':>16} {'-':>15} {d['tacf20']:>12.3f} {d['dspread']:>10.1f} "
                             f"{d['npaths']:>7.1f}")
                continue
            dd = dw = ""
            if m != "proposed":
                dd = f"{d['d_rmse']:+.4f} +- {d['d_rmse_se']:.4f}"
                dw = f"{d['d_w1']:+.1f} +- {d['d_w1_se']:.1f}"
            lines.append(f"{v:<14} {LABELS[m]:<27} {d['rmse']:>7.4f} +- {d['rmse_se']:<6.4f} "
                         f"{d['w1']:>6.1f} +- {d['w1_se']:<5.1f} {d['tacf20']:>12.3f} {d['dspread']:>10.1f} "
                         f"{d['npaths']:>7.1f} {dd:>17} {dw:>15}")
        g = doc["goals"]
        lines.append(f"{v:<14} goals: lowest RMSE {g['lowest_rmse']} (beyond SE {g['rmse_beyond_se']}), lowest W1 "
                     f"{g['lowest_w1']} (beyond SE {g['w1_beyond_se']}), |TACF|@20ms within 0.05 "
                     f"{g['tacf20_within_0.05']} ({doc['proposed']['tacf20_minus_rt']:+.3f}), RMS DS within 10 % "
                     f"{g['dspread_within_10pct']} ({100 * doc['proposed']['dspread_rel_rt']:+.1f} %)")
        lines.append(f"{v:<14} ({s['n_window_links']} window-links, {s['n_clusters']} unordered-link "
                     f"clusters, dt {s['dt_s'] * 1e3:.3g} ms, {view})")
    return "\n".join(lines)


def street_table(all_res: dict, view: str = "sub") -> str:
    """RMSE |TACF| per street type (manifest["streets"]) and model."""
    models = [m for m in MODELS if any(m in r["models"] for r in all_res.values())]
    lines = [f"{'set':<14} {'street':<11} {'pairs':>5} " + " ".join(f"{m[:14]:>14}" for m in models)]
    for v, r in all_res.items():
        st = np.asarray(r.get("street", []))
        for s in sorted(set(st.tolist())):
            sel = st == s
            cells = []
            for m in models:
                e = np.asarray(r["views"][view][m]["rmse"]) if m in r["models"] else np.zeros(0)
                cells.append(f"{e[sel].mean():>14.4f}" if e.size == sel.size else f"{'n/a':>14}")
            lines.append(f"{v:<14} {s:<11} {int(sel.sum()):>5} " + " ".join(cells))
    return "\n".join(lines)
