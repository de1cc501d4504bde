"""Public API of the channel model: one stateful object per V2V link.

    from somv2v.channel.api import LinkChannel, ChannelParams
    link = LinkChannel(ChannelParams.load("medium"), seed=7, consistent=True)
    res = link.update(t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel)
    res.delay_s, res.gain, res.doppler_hz, res.kind, res.summary

``update`` is called once per LiDAR frame (10 Hz) with that frame's recognised 10x10 scatterer
density map (per m^2), its box (xmin, ymin, xmax, ymax) in world metres, the 3x80x80 ScaR feature
maps (density, max height, position encoding) on the same box, and the antenna positions and
velocities (world frame). It returns the CIR valid from ``t_s`` until the next frame: path delays,
complex baseband gains at ``t_s``, Dopplers at fc and kinds (0 LoS, 1 ground, 2 static, 3 dynamic).
Within the frame the gain of path p at time t is ``gain[p] * exp(j*2*pi*doppler_hz[p]*(t - t_s))``
(see ``ChannelResult.gains_at``); ``somv2v.channel.tvtf.tvtf`` gives H(t, f).

Bad inputs (NaN, wrong shape, inverted box) raise ``ChannelInputError`` (a ``SomError``).
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from somv2v import FC

from . import cir
from .clusters import BlobTracker, cluster_labels, twin_paths
from .errors import ChannelInputError
from .params import ChannelParams
from .clusters import _hash
from .scatterers import (DYNAMIC, STATIC, cell_size, check_inputs, classify,
                         counts_from_density, fallback_scatterers, ground_blocked, label_cell_of,
                         los_blocked, sample_in_cells, sample_on_lidar)

__all__ = ["LinkChannel", "ChannelResult", "ChannelParams", "ChannelInputError", "pair_seed",
           "KIND_LOS", "KIND_GROUND", "KIND_STATIC", "KIND_DYNAMIC"]

KIND_LOS, KIND_GROUND, KIND_STATIC, KIND_DYNAMIC = cir.KIND_LOS, cir.KIND_GROUND, cir.KIND_STATIC, cir.KIND_DYNAMIC


def pair_seed(base: int, a: str, b: str) -> int:
    """Seed of the *unordered* pair {a, b}: A->B and B->A get the same draws (issue 11). The model is
    reciprocal for equal inputs (LoS, ground, twin paths and Dopplers are symmetric in Tx/Rx), so
    the two directions of a link give the same channel."""
    lo, hi = sorted((str(a), str(b)))
    return (int(base) + zlib.crc32(f"{lo}|{hi}".encode())) % (1 << 31)


@dataclass
class ChannelResult:
    """The CIR of one link for one frame (valid from ``t_s`` until the next update)."""
    t_s: float
    delay_s: np.ndarray        # float64 [P]
    gain: np.ndarray           # complex64 [P], complex baseband amplitude at t_s (path gain included)
    doppler_hz: np.ndarray     # float32 [P], at fc
    kind: np.ndarray           # uint8 [P]: 0 LoS, 1 ground, 2 static, 3 dynamic
    summary: dict              # distance_m, k_factor_db, rms_delay_spread_s, doppler_spread_hz, path_gain_db, ...
    born_s: np.ndarray = field(default_factory=lambda: np.zeros(0))   # float64 [P]: birth time of the path's scatterer
    fc_hz: float = FC
    vartheta: float = 0.0
    scatterers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))   # float32 [K,3] world frame
    scatterer_class: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))     # uint8 [K]: 0 static, 1 dynamic, 2 unknown (msgs SCAT_*)
    scatterer_cluster: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))   # int32 [K], -1 none; ids unique per frame

    @property
    def n_paths(self) -> int:
        return int(self.delay_s.size)

    def gains_at(self, t_s: float) -> np.ndarray:
        """Complex gains at time t_s inside this frame (Doppler phase rotation)."""
        return (self.gain * np.exp(2j * np.pi * self.doppler_hz.astype(np.float64) * (t_s - self.t_s))).astype(np.complex64)


def summarize(delay, gain, doppler, kind, distance) -> dict:
    p = np.abs(gain.astype(np.complex128)) ** 2
    tot = float(p.sum())
    if tot <= 0:
        return {"distance_m": float(distance), "k_factor_db": float("-inf"), "rms_delay_spread_s": 0.0,
                "doppler_spread_hz": 0.0, "path_gain_db": float("-inf"), "n_paths": int(p.size)}
    w = p / tot
    md = float(np.dot(w, delay))
    mf = float(np.dot(w, doppler))
    p_los = float(p[kind == KIND_LOS].sum())
    rest = tot - p_los
    return {
        "distance_m": float(distance),
        "k_factor_db": float(10 * np.log10(p_los / rest)) if rest > 0 and p_los > 0 else (float("inf") if p_los > 0 else float("-inf")),
        "rms_delay_spread_s": float(np.sqrt(max(np.dot(w, (delay - md) ** 2), 0.0))),
        "doppler_spread_hz": float(np.sqrt(max(np.dot(w, (doppler - mf) ** 2), 0.0))),
        "path_gain_db": float(10 * np.log10(tot)),
        "n_paths": int(p.size),
    }


class LinkChannel:
    """Stateful channel of one Tx-Rx link (paper Sec. IV).

    consistent=True: a scatterer that persists from frame to frame (it still falls in a cell that
    asks for scatterers) keeps its position and random draws (phase, rho, virtual delay); cells
    that ask for fewer lose their youngest ones (deaths), cells that ask for more get new ones
    (births). consistent=False: every frame draws everything afresh (the paper's baseline).
    """

    def __init__(self, params: ChannelParams | None = None, seed: int = 0, consistent: bool = True, fc_hz: float = FC):
        self.params = params if params is not None else ChannelParams()
        self.seed = int(seed)
        self.consistent = bool(consistent)
        self.fc = float(fc_hz)
        self.lam = 299_792_458.0 / self.fc
        self.rng = np.random.default_rng(self.seed)
        self.tracker = BlobTracker(self.params.h_th_m, self.params.v_track_max_mps)
        self._t = None
        self._next_id = 0
        self._empty_state()
        self._los_phase0 = self.rng.uniform(0, 2 * np.pi)
        self._gr_phase0 = self.rng.uniform(0, 2 * np.pi)

    # ---- state ---------------------------------------------------------------------------------
    def _empty_state(self):
        self.pos = np.zeros((0, 3))
        self.ids = np.zeros(0, np.int64)
        self.cls = np.zeros(0, np.uint8)
        self.vel = np.zeros((0, 3))
        self.phase0 = np.zeros(0)
        self.rho_n = np.zeros(0)      # standard normal, scaled by sigma_rho of the class at use
        self.u_v = np.zeros(0)        # Exp(1), scaled by tau_virtual_mean_s at use
        self.born = np.zeros(0)

    @property
    def last_t_s(self) -> float | None:
        """Time of the last update (None before the first): a source that restarts should ``reset()``."""
        return self._t

    def reset(self):
        """Forget all scatterers and tracks; the same seed replays the same random draws."""
        self.__init__(self.params, self.seed, self.consistent, self.fc)

    def _draw(self, n, t):
        r = self.rng
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids, r.uniform(0, 2 * np.pi, n), r.standard_normal(n), r.exponential(1.0, n), np.full(n, t)

    def _sample(self, counts, box, fmaps):
        if self.params.placement == "lidar":
            return sample_on_lidar(counts, box, self.rng, fmaps)
        return sample_in_cells(counts, box, self.rng)

    def _positions(self, t, counts, box, fmaps):
        """xy [N,2], flat label cells [N], persistence mask [N] for this frame (births appended)."""
        if not self.consistent or self._t is None or self.pos.shape[0] == 0:
            xy, cells = self._sample(counts, box, fmaps)
            n = xy.shape[0]
            self.ids, self.phase0, self.rho_n, self.u_v, self.born = self._draw(n, t)
            self.pos = np.zeros((n, 3))
            self.vel = np.zeros((n, 3))
            # consistent=False redraws the *scatterers* only: LoS and ground stay deterministic
            # (their phase follows -2 pi fc tau), as in the no-consistency reference (Huang et al.)
            return xy, cells, np.zeros(n, bool)
        dt = t - self._t
        pred = self.pos[:, :2] + self.vel[:, :2] * (dt if 0 < dt <= 1.0 else 0.0)
        cells = label_cell_of(pred, box)
        flat = counts.reshape(-1)
        inside = cells >= 0
        order = np.flatnonzero(inside)
        order = order[np.lexsort((self.ids[order], cells[order]))]      # by cell, oldest first
        cs = cells[order]
        first = np.searchsorted(cs, cs)                                  # index of first of its cell
        rank = np.arange(cs.size) - first
        keep = order[rank < flat[cs]]
        keep.sort()
        kept_per_cell = np.bincount(cells[keep], minlength=flat.size)
        need = np.maximum(flat - kept_per_cell, 0).reshape(counts.shape)
        bxy, bcells = self._sample(need, box, fmaps)
        nb = bxy.shape[0]
        ids, ph, rh, uv, bo = self._draw(nb, t)
        self.ids = np.concatenate([self.ids[keep], ids])
        self.phase0 = np.concatenate([self.phase0[keep], ph])
        self.rho_n = np.concatenate([self.rho_n[keep], rh])
        self.u_v = np.concatenate([self.u_v[keep], uv])
        self.born = np.concatenate([self.born[keep], bo])
        old_z = self.pos[keep, 2]
        old_cls = self.cls[keep]
        self.pos = np.zeros((keep.size + nb, 3))
        self.pos[: keep.size, 2] = old_z
        self._old_cls = old_cls
        self.vel = np.zeros((keep.size + nb, 3))
        xy = np.concatenate([pred[keep], bxy])
        return xy, np.concatenate([cells[keep], bcells]), np.arange(keep.size + nb) < keep.size

    # ---- one frame -----------------------------------------------------------------------------
    def update(self, t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel) -> ChannelResult:
        return self._paths(self._frame(t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel))

    def _frame(self, t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel, track=True) -> "_Frame":
        """The per-link, RNG-dependent part of a frame: check the inputs, move/birth/kill the scatterers,
        classify them, track the LiDAR blobs, test the LoS and ground legs. The batched model
        (somv2v/channel/batch.py) runs the same code per link (classifying all links at once between
        _start and _finish) and vectorises the rest; with track=False it updates the tracker itself."""
        st = self._start(t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel)
        cls, z = classify(st.xy, st.cells, st.fmaps, st.box, self.params.h_th_m, st.z_ant)
        return self._finish(st, cls, z, track)

    def _start(self, t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel) -> "_Start":
        """Check the inputs; this frame's scatterer positions (births drawn from the link's rng)."""
        density, box, fmaps, tx, rx, vt, vr = check_inputs(density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel)
        t = float(t_s)
        if self._t is not None and t < self._t:
            raise ChannelInputError(f"time went backwards ({t} s after {self._t} s); call reset() first")
        counts = counts_from_density(density, box)
        xy, cells, persist = self._positions(t, counts, box, fmaps)
        return _Start(t, box, fmaps, tx, rx, vt, vr, xy, cells, persist, 0.5 * (tx[2] + rx[2]))

    def _finish(self, st: "_Start", cls, z, track=True, los=None, ground=None) -> "_Frame":
        """Store the classified scatterers, track the LiDAR blobs, test the LoS and ground legs
        (los, ground: cir.los / cir.ground of this frame when the caller has them already)."""
        p = self.params
        persist = st.persist
        if persist.any():
            # a persisting scatterer keeps its height unless its class changed
            same = persist & (np.concatenate([self._old_cls, np.zeros(int((~persist).sum()), np.uint8)]) == cls)
            z = np.where(same, self.pos[:, 2], z)
        self.pos[:, :2] = st.xy
        self.pos[:, 2] = z
        self.cls = cls
        if track:
            self.tracker.update(st.t, st.fmaps, st.box)
        self._t = st.t
        blocked = bool(p.los_blockage and los_blocked(st.fmaps, st.box, st.tx, st.rx))
        return self._geometry(st.t, st.box, st.tx, st.rx, st.vt, st.vr, blocked, st.fmaps, los, ground)

    def _geometry(self, t, box, tx, rx, vt, vr, blocked=False, fmaps=None, los=None, ground=None) -> "_Frame":
        """The scalars of a frame: LoS and ground paths, the ground legs' blockage, DBSCAN's eps and
        the scatterers' groups (0 static and unknown if so configured, 1 dynamic, -1 left out)."""
        p = self.params
        dx, dy = cell_size(box)
        grp = np.where(self.cls == DYNAMIC, 1, np.where((self.cls == STATIC) | p.unknown_as_static, 0, -1))
        tau_l, f_l, dist = cir.los(tx, rx, vt, vr, self.lam) if los is None else los
        tau_g, f_g, g_pt = cir.ground(tx, rx, vt, vr, self.lam) if ground is None else ground
        gr_blocked = bool(p.los_blockage and fmaps is not None and ground_blocked(fmaps, box, tx, rx, g_pt))
        return _Frame(t, box, tx, rx, vt, vr, blocked, fmaps, dx, dy, p.dbscan_eps_cells * max(dx, dy), grp,
                      tau_l, f_l, dist, p.k_factor_at(dist), tau_g, f_g, gr_blocked)

    def _fallback(self, fmaps, box, tx, rx, vt, vr, dynamic, tau_l, lam):
        """NLoS paths via LiDAR-seen surfaces of a class that has no recognised scatterer this frame.
        Draws (phase, rho) come from a hash of (link seed, feature cell): stable while the cell is."""
        p = self.params
        z_ant = 0.5 * (tx[2] + rx[2])
        pos, cid = fallback_scatterers(fmaps, box, tx, rx, p.h_th_m, z_ant, dynamic, p.fallback_scatterers)
        if pos.shape[0] == 0:
            return None
        vel = np.zeros((pos.shape[0], 3))
        if dynamic:
            dx, dy = cell_size(box)
            vel = self.tracker.velocity_at(pos[:, :2], max(dx, dy), p.v_dyn_default)
        tau, fd = cir.nlos(tx, rx, vt, vr, pos, pos, vel, vel, np.zeros(pos.shape[0]), lam)
        h = _hash(cid + (1 << 20) * int(dynamic), self.seed)
        u1 = (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)
        tau, fd = self._causal(tau, fd, tau_l)
        return pos, tau, fd, 2 * np.pi * u1

    def _causal(self, tau, fd, tau_l):
        """No path before the LoS. A clamped path's delay follows the LoS delay, so its Doppler is the
        LoS Doppler: phase (from the delay) and Doppler stay consistent (issue 11)."""
        late = tau < tau_l[0]
        if np.any(late):
            tau = np.where(late, tau_l[0], tau)
            fd = np.where(late, tau_l[1], fd)
        return tau, fd

    def _paths(self, fr: "_Frame") -> ChannelResult:
        p = self.params
        lam = self.lam
        box, tx, rx, vt, vr, blocked, fmaps = fr.box, fr.tx, fr.rx, fr.vt, fr.vr, fr.blocked, fr.fmaps
        dx, dy, eps, grp = fr.dx, fr.dy, fr.eps, fr.grp
        tau_l, f_l, dist, tau_g, f_g, gr_blocked = fr.tau_l, fr.f_l, fr.dist, fr.tau_g, fr.f_g, fr.gr_blocked
        clus = np.full(self.pos.shape[0], -1, np.int32)
        idx = np.flatnonzero(grp >= 0)
        present = [not gr_blocked, False, False]
        if idx.size:
            pos = self.pos[idx]
            g = grp[idx]
            # one DBSCAN for both classes: the classes are moved 1e7 m apart so they never mix
            xy = pos[:, :2].copy()
            xy[:, 0] += 1e7 * g
            lab = cluster_labels(xy, eps, p.dbscan_min_samples)
            clus[idx] = lab
            k = int(lab.max()) + 1
            cnt = np.bincount(lab, minlength=k)
            cgrp = np.zeros(k, np.int64)
            cgrp[lab] = g
            dyn_c = np.flatnonzero(cgrp == 1)
            if dyn_c.size:
                cen = np.stack([np.bincount(lab, weights=pos[:, c], minlength=k) for c in range(2)], 1) / cnt[:, None]
                vcl = np.zeros((k, 3))
                vcl[dyn_c] = self.tracker.velocity_at(cen[dyn_c], max(dx, dy), p.v_dyn_default)
                self.vel[idx] = vcl[lab]
            a, b, pr = twin_paths(pos, self.ids[idx], lab, tx, rx, self.seed, cgrp)
            pg = g[pr]
            tau_v = np.where(a == b, 0.0, p.tau_virtual_mean_s * self.u_v[idx[pr]])
            tau, fd = cir.nlos(tx, rx, vt, vr, pos[a], pos[b], self.vel[idx[a]], self.vel[idx[b]], tau_v, lam)
            tau, fd = self._causal(tau, fd, (tau_l, f_l))
            chi = np.where(pg == 1, p.chi_d, p.chi_s)
            nu = np.where(pg == 1, p.nu_d, p.nu_s)
            sig = np.where(pg == 1, p.sigma_rho_d_db, p.sigma_rho_s_db)
            pw = cir.nlos_power(tau, sig * self.rho_n[idx[pr]], chi, nu)
            tot = np.bincount(pg, weights=pw, minlength=2)
            present[1] = tot[0] > 0
            present[2] = tot[1] > 0
            rel = pw / np.where(tot[pg] > 0, tot[pg], 1.0)
            kind_n = np.where(pg == 1, cir.KIND_DYNAMIC, cir.KIND_STATIC).astype(np.uint8)
            ph_n = self.phase0[idx[pr]]
            born_n = self.born[idx[pr]]
        else:
            pg = rel = tau = fd = ph_n = born_n = np.zeros(0)
            pg = pg.astype(np.int64)
            kind_n = np.zeros(0, np.uint8)
        thetas = p.thetas(dist, blocked)
        if fmaps is not None and p.fallback_scatterers > 0:
            # a class with a positive share but no recognised scatterer: fallback scatterers on the
            # LiDAR's surfaces of that class carry its power (not the ground, issue 11)
            for c in (0, 1):
                if present[1 + c] or thetas[1 + c] <= 0:
                    continue
                fb = self._fallback(fmaps, box, tx, rx, vt, vr, c == 1, (tau_l, f_l), lam)
                if fb is None:
                    continue
                _, tf, ff, phf = fb
                chi, nu = (p.chi_d, p.nu_d) if c == 1 else (p.chi_s, p.nu_s)
                pwf = cir.nlos_power(tf, 0.0, chi, nu)
                if pwf.sum() <= 0:
                    continue
                pg = np.concatenate([pg, np.full(tf.size, c, np.int64)])
                rel = np.concatenate([rel, pwf / pwf.sum()])
                tau = np.concatenate([tau, tf])
                fd = np.concatenate([fd, ff])
                ph_n = np.concatenate([ph_n, phf])
                born_n = np.concatenate([born_n, np.full(tf.size, -np.inf)])
                kind_n = np.concatenate([kind_n, np.full(tf.size, cir.KIND_DYNAMIC if c == 1 else cir.KIND_STATIC, np.uint8)])
                present[1 + c] = True
        w, scale = self._weights(fr, thetas, present)
        power = np.concatenate([[w[0], w[1]], rel * w[2 + pg]]) * scale
        delay = np.concatenate([[tau_l, tau_g], tau])
        dop = np.concatenate([[f_l, f_g], fd])
        phase = cir.path_phase(np.concatenate([[self._los_phase0, self._gr_phase0], ph_n]), delay, self.fc)
        gain = (np.sqrt(power) * np.exp(1j * phase)).astype(np.complex64)
        kind = np.concatenate([np.array([cir.KIND_LOS, cir.KIND_GROUND], np.uint8), kind_n])
        born = np.concatenate([[-np.inf, -np.inf], born_n])
        return self._result(fr, delay, gain, dop, kind, born, clus)

    def _weights(self, fr: "_Frame", thetas, present):
        """Component powers (LoS, GR, static, dynamic) and the path gain (linear) of the frame."""
        p = self.params
        w = cir.component_weights(0.0 if fr.blocked else fr.k_lin, thetas, present)
        if fr.blocked:
            g_db = p.pl_nlos_intercept_db - 10 * p.pl_nlos_exponent * math.log10(max(fr.dist, 1.0))
        else:
            g_db = p.pl_intercept_db - 10 * p.pl_exponent * math.log10(max(fr.dist, 1.0))
        return w, 10 ** (g_db / 10)

    def _result(self, fr: "_Frame", delay, gain, dop, kind, born, clus) -> ChannelResult:
        """Drop the blocked LoS / ground paths, summarise, and wrap the frame's paths and scatterers."""
        if fr.blocked or fr.gr_blocked:
            # the LoS path dies (rectangular window R(t) = 0 while the LiDAR sees an obstacle), and so
            # does the ground reflection when one of its legs is blocked
            keep = np.ones(delay.size, bool)
            keep[0] = not fr.blocked
            keep[1] = not fr.gr_blocked
            delay, gain, dop, kind, born = delay[keep], gain[keep], dop[keep], kind[keep], born[keep]
        summary = summarize(delay, gain, dop, kind, fr.dist)
        summary["n_static"] = int(np.count_nonzero(kind == cir.KIND_STATIC))
        summary["n_dynamic"] = int(np.count_nonzero(kind == cir.KIND_DYNAMIC))
        summary["los_blocked"] = fr.blocked
        summary["ground_blocked"] = fr.gr_blocked
        return ChannelResult(t_s=fr.t, delay_s=delay, gain=gain, doppler_hz=dop.astype(np.float32), kind=kind,
                             summary=summary, born_s=born, fc_hz=self.fc, vartheta=self.params.vartheta,
                             scatterers=self.pos.astype(np.float32), scatterer_class=self.cls.copy(),
                             scatterer_cluster=clus)


@dataclass
class _Start:
    """One link's frame after its input checks and scatterer positions (LinkChannel._start)."""
    t: float
    box: np.ndarray
    fmaps: np.ndarray
    tx: np.ndarray
    rx: np.ndarray
    vt: np.ndarray
    vr: np.ndarray
    xy: np.ndarray        # [N, 2] this frame's scatterers, persisting ones first
    cells: np.ndarray     # [N] their flat label cells
    persist: np.ndarray   # [N] bool
    z_ant: float


@dataclass
class _Frame:
    """One link's frame after its per-link steps (LinkChannel._frame): what the path computation needs."""
    t: float
    box: np.ndarray
    tx: np.ndarray
    rx: np.ndarray
    vt: np.ndarray
    vr: np.ndarray
    blocked: bool
    fmaps: np.ndarray | None
    dx: float
    dy: float
    eps: float          # DBSCAN radius (m)
    grp: np.ndarray     # int [N] per scatterer: 0 static (and unknown if so configured), 1 dynamic, -1 left out
    tau_l: float
    f_l: float
    dist: float
    k_lin: float
    tau_g: float
    f_g: float
    gr_blocked: bool
