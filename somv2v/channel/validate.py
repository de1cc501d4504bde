"""Verification against ray tracing (paper Sec. VI-B, VI-C): Figs. 11-14 and the error table.

Evaluation windows are runs of consecutive snapshots of the *held-out* split (``test`` by default;
the parameters were fitted on ``train``). A window has ``warmup`` frames (the model's velocity
tracker and scatterer state settle) and then the frames covering the averaging window W plus the
largest lag. For every window and link, the ray-traced paths and every model go through the same
``tvtf_series`` and ``stats`` functions on the same time/frequency grid:

* TACF: Lambda(dt) = mean over t' in [t0, t0+W) and over the 2 GHz band of H*(t', f) H(t'+dt, f);
  |TACF| normalised by Lambda(0); error = RMSE of |TACF| over lags 0..50 ms.
* DPSD: Fourier transform of the TACF over lags +-100 ms (Bartlett lag window), normalised to unit
  mass; error = Wasserstein-1 (earth mover's) distance in Hz between model and ray-tracing DPSDs.
Errors are averaged over all (window, link) pairs of a VTD.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from somv2v import FC

from . import stats
from .api import LinkChannel
from .baselines import RandomPositionsChannel, tr38901_paths
from .errors import ChannelDatasetError
from .params import ChannelParams
from .rtdata import RTDataset, contiguous_runs
from .tvtf import band, tvtf_series

MODELS = ("proposed", "proposed_lidar", "3gpp_38901", "random_positions", "no_consistency")
LABELS = {"rt": "ray tracing", "proposed": "proposed", "proposed_lidar": "proposed, LiDAR placement", "3gpp_38901": "3GPP TR 38.901 (UMi)",
          "random_positions": "random scatterer positions", "no_consistency": "no time consistency"}


@dataclass
class ValidateConfig:
    split: str = "test"
    windows: int = 6            # evaluation windows per VTD (each with all links)
    warmup: int = 2             # frames before the window
    averaging_s: float = 0.5    # W
    max_lag_s: float = 0.1
    rmse_lag_s: float = 0.05
    dt_s: float = 5e-4          # 2 kHz sampling (Nyquist 1 kHz; checked against the ray-traced |f_D|)
    n_freq: int = 128
    seed: int = 0
    with_3gpp: bool = True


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


def _link_seed(vtd, snap, li, base):
    return zlib.crc32(f"{vtd}/{snap}/{li}/{base}".encode())


def evaluate_vtd(ds: RTDataset, params: ChannelParams, cfg: ValidateConfig, log=print) -> dict:
    wins = pick_windows(ds, cfg)
    freqs = band(FC, 2e9, cfg.n_freq)
    n_win = int(round(cfg.averaging_s / cfg.dt_s))
    max_lag = int(round(cfg.max_lag_s / cfg.dt_s))
    n_rmse = int(round(cfg.rmse_lag_s / cfg.dt_s))
    n_t = n_win + max_lag
    pairs, geoms = [], []
    for w in wins:
        for li in range(len(ds.links)):
            pairs.append((w, li))
    res = {m: {"tacf": [], "dpsd": [], "rmse": [], "w1": []} for m in MODELS}
    res["rt"] = {"tacf": [], "dpsd": []}
    model_frames = {}
    max_fd = 0.0
    for w, li in pairs:
        snaps = w
        t0 = ds.time_of(snaps[cfg.warmup])
        seed = _link_seed(ds.vtd, snaps[0], li, cfg.seed)
        p_lidar = ChannelParams.from_dict({**params.to_dict(), "placement": "lidar"})
        chans = {"proposed": LinkChannel(params, seed=seed, consistent=True),
                 "proposed_lidar": LinkChannel(p_lidar, seed=seed, consistent=True),
                 "no_consistency": LinkChannel(params, seed=seed, consistent=False),
                 "random_positions": RandomPositionsChannel(params, seed=seed, consistent=True)}
        frames = {m: [] for m in chans}
        rt_frames = []
        los_first = True
        for k, s in enumerate(snaps):
            ls = ds.link(s, li)
            for m, ch in chans.items():
                r = ch.update(ls.t_s, ls.density, ls.box, ls.features, ls.tx_pos, ls.rx_pos, ls.tx_vel, ls.rx_vel)
                if k >= cfg.warmup:
                    frames[m].append(r)
                    if m == "proposed" and k == cfg.warmup:
                        los_first = not r.summary.get("los_blocked", False)
            if k >= cfg.warmup:
                rt_frames.append(ls.rt)
                if ls.rt.doppler_hz.size:
                    max_fd = max(max_fd, float(np.abs(ls.rt.doppler_hz).max()))
                if k == cfg.warmup:
                    geoms.append({"tx_pos": ls.tx_pos, "rx_pos": ls.rx_pos, "tx_vel": ls.tx_vel,
                                  "rx_vel": ls.rx_vel, "los": los_first, "t0": t0})
        model_frames[(w[0], li)] = (t0, rt_frames, frames)
    if max_fd > 0.5 / cfg.dt_s:
        log(f"warning: ray-traced Doppler up to {max_fd:.0f} Hz exceeds the Nyquist limit {0.5 / cfg.dt_s:.0f} Hz")
    g3 = None
    if cfg.with_3gpp:
        try:
            g3 = tr38901_paths(geoms, n_t, cfg.dt_s, seed=cfg.seed)
        except ImportError as exc:
            log(f"3GPP baseline skipped: {exc}")
    for idx, (w, li) in enumerate(pairs):
        t0, rt_frames, frames = model_frames[(w[0], li)]
        tg = t0 + np.arange(n_t) * cfg.dt_s
        Hs = {"rt": tvtf_series(rt_frames, tg, freqs)}
        for m in ("proposed", "proposed_lidar", "random_positions", "no_consistency"):
            Hs[m] = tvtf_series(frames[m], tg, freqs)
        if g3 is not None:
            Hs["3gpp_38901"] = g3[idx].tvtf(freqs, n_t)
        out = {}
        for m, H in Hs.items():
            acf = stats.tacf(H, n_win, max_lag)
            fd, S = stats.dpsd(acf, cfg.dt_s)
            out[m] = (stats.normalise(acf), S)
        res["rt"]["tacf"].append(out["rt"][0])
        res["rt"]["dpsd"].append(out["rt"][1])
        for m in MODELS:
            if m not in out:
                continue
            a, S = out[m]
            res[m]["tacf"].append(a)
            res[m]["dpsd"].append(S)
            res[m]["rmse"].append(stats.rmse(a[: n_rmse + 1], out["rt"][0][: n_rmse + 1]))
            res[m]["w1"].append(stats.wasserstein1(fd, S, out["rt"][1]))
    streets = ds.manifest.get("streets") or ["?"] * len(ds.links)
    res["street"] = [streets[li] for _, li in pairs]
    res["lags_s"] = np.arange(max_lag + 1) * cfg.dt_s
    res["doppler_hz"] = fd
    res["windows"] = wins
    res["n_pairs"] = len(pairs)
    res["n_rmse"] = n_rmse
    res["first_window_inputs"] = [[ds.link(s, li) for s in wins[0]] for li in range(len(ds.links))]
    return res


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


def make_figures(all_res: dict, params: dict, outdir: Path, cfg: ValidateConfig) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    outdir.mkdir(parents=True, exist_ok=True)
    paths = []
    vtds = list(all_res)
    # Fig. 11: FCF per band, proposed model, highest VTD available, first evaluation pair
    v = "high" if "high" in all_res else vtds[0]
    df, fcf = fcf_bands(all_res[v]["first_window_inputs"], params[v], cfg.warmup)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for fb, c in fcf.items():
        ax.plot(df / 1e6, c, label=f"{fb / 1e9:.0f} GHz")
    ax.set_xlabel("frequency separation (MHz)"); ax.set_ylabel("|FCF| (normalised)")
    ax.set_title(f"Fig. 11: FCF per band, proposed, {v} VTD, mean of "
                 f"{len(all_res[v]['first_window_inputs'])} links x 16 seeds (vartheta={params[v].vartheta:.3g})", fontsize=8)
    ax.legend(); ax.grid(alpha=0.3)
    paths.append(outdir / "fig11_fcf_bands.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    # Fig. 12: proposed TACF per VTD at two instants (first and last window, mean over links)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for k, v in enumerate(vtds):
        r = all_res[v]
        L = len(r["windows"])
        nl = r["n_pairs"] // L
        A = np.stack(r["proposed"]["tacf"]).reshape(L, nl, -1).mean(axis=1)
        t_a, t_b = r["windows"][0][cfg.warmup], r["windows"][-1][cfg.warmup]
        ax.plot(r["lags_s"] * 1e3, A[0], color=f"C{k}", label=f"{v}, snapshot {t_a}")
        ax.plot(r["lags_s"] * 1e3, A[-1], color=f"C{k}", ls="--", label=f"{v}, snapshot {t_b}")
    ax.set_xlabel("time separation (ms)"); ax.set_ylabel("|TACF| (normalised)")
    ax.set_title("Fig. 12: TACF of the proposed model per VTD, two instants", fontsize=9)
    ax.legend(fontsize=7); ax.grid(alpha=0.3)
    paths.append(outdir / "fig12_tacf_vtd.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    # Fig. 13: DPSD proposed vs RT per VTD (mean over pairs)
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, v in enumerate(vtds):
        r = all_res[v]
        f = r["doppler_hz"]
        sel = np.abs(f) <= 600
        ax.plot(f[sel], np.mean(r["rt"]["dpsd"], axis=0)[sel], color=f"C{k}", ls="--", label=f"RT, {v}")
        ax.plot(f[sel], np.mean(r["proposed"]["dpsd"], axis=0)[sel], color=f"C{k}", label=f"proposed, {v}")
    ax.set_xlabel("Doppler frequency (Hz)"); ax.set_ylabel("DPSD (normalised)")
    ax.set_title("Fig. 13: DPSD, proposed model vs ray tracing", fontsize=9)
    ax.legend(fontsize=7); ax.grid(alpha=0.3)
    paths.append(outdir / "fig13_dpsd_vs_rt.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    # Fig. 14: TACF of RT, proposed and baselines, one panel per VTD
    fig, axs = plt.subplots(1, len(vtds), figsize=(4.5 * len(vtds), 4), squeeze=False)
    for ax, v in zip(axs[0], vtds):
        r = all_res[v]
        lag = r["lags_s"] * 1e3
        ax.plot(lag, np.mean(r["rt"]["tacf"], axis=0), "k", lw=2, label=LABELS["rt"])
        for m in MODELS:
            if r[m]["tacf"]:
                ax.plot(lag, np.mean(r[m]["tacf"], axis=0), label=LABELS[m])
        ax.axvline(cfg.rmse_lag_s * 1e3, color="grey", ls=":", lw=1)
        ax.set_title(f"{v} VTD ({r['n_pairs']} window-links)", fontsize=9)
        ax.set_xlabel("time separation (ms)"); ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("|TACF| (normalised)")
    axs[0][0].legend(fontsize=7)
    fig.suptitle("Fig. 14: TACF, ray tracing vs proposed vs baselines", fontsize=10)
    paths.append(outdir / "fig14_tacf_baselines.png"); fig.tight_layout(); fig.savefig(paths[-1], dpi=110); plt.close(fig)
    return paths


def error_table(all_res: dict) -> str:
    """Per VTD and model: mean +- std over window-links of the two errors, and the paired difference
    of the TACF error to the proposed model's (mean +- standard error; > 0 = worse than proposed)."""
    lines = [f"{'VTD':<7} {'model':<27} {'pairs':>5} {'RMSE|TACF| 0-50ms':>19} {'W1(DPSD) Hz':>14} "
             f"{'dRMSE vs proposed':>19}"]
    for v, r in all_res.items():
        best = min((m for m in MODELS if r[m]["rmse"]), key=lambda m: np.mean(r[m]["rmse"]))
        ref = np.asarray(r["proposed"]["rmse"])
        for m in MODELS:
            if not r[m]["rmse"]:
                lines.append(f"{v:<7} {LABELS[m]:<27} {'-':>5} {'n/a':>19} {'n/a':>14}")
                continue
            e, w = np.asarray(r[m]["rmse"]), np.asarray(r[m]["w1"])
            if m == "proposed" or e.size != ref.size:
                dd = f"{'-':>19}"
            else:
                d = e - ref
                dd = f"{d.mean():+9.4f} +- {d.std(ddof=1) / np.sqrt(d.size):.4f}"
            star = " *" if m == best else ""
            lines.append(f"{v:<7} {LABELS[m]:<27} {e.size:>5} {e.mean():>9.4f} +- {e.std():<6.4f} "
                         f"{w.mean():>7.1f} +- {w.std():<5.1f} {dd}{star}")
    return "\n".join(lines)


def street_table(all_res: dict) -> str:
    """RMSE |TACF| per street type (manifest["streets"]) and model."""
    lines = [f"{'VTD':<7} {'street':<11} {'pairs':>5} " + " ".join(f"{m[:14]:>14}" for m in MODELS)]
    for v, r in all_res.items():
        st = np.asarray(r.get("street", []))
        for s in sorted(set(st.tolist())):
            sel = st == s
            cells = []
            for m in MODELS:
                e = np.asarray(r[m]["rmse"])
                cells.append(f"{e[sel].mean():>14.4f}" if e.size == sel.size else f"{'n/a':>14}")
            lines.append(f"{v:<7} {s:<11} {int(sel.sum()):>5} " + " ".join(cells))
    return "\n".join(lines)


def trends_table(all_res: dict, lag_s: float = 0.02) -> str:
    lines = [f"{'VTD':<7} {'source':<12} {'|TACF|@' + str(int(lag_s * 1e3)) + 'ms':>12} {'RMS Doppler spread Hz':>22}"]
    for v, r in all_res.items():
        k = int(round(lag_s / (r["lags_s"][1] - r["lags_s"][0])))
        f = r["doppler_hz"]
        for src, key in (("ray tracing", "rt"), ("proposed", "proposed")):
            tac = np.mean([a[k] for a in r[key]["tacf"]])
            spreads = []
            for S in r[key]["dpsd"]:
                mu = np.dot(f, S)
                spreads.append(math.sqrt(max(np.dot(S, (f - mu) ** 2), 0.0)))
            lines.append(f"{v:<7} {src:<12} {tac:>12.3f} {np.mean(spreads):>22.1f}")
    return "\n".join(lines)
