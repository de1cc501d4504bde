"""The batched channel model: all links of a channel worker in one vectorised update (issue 13).

    from somv2v.channel.batch import ChannelBatch
    batch = ChannelBatch([LinkChannel(params, seed=pair_seed(0, a, b)) for a, b in pairs])
    results = batch.update([(t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel), None, ...])

Why: a link has a few scatterers and ~10 paths, so ``LinkChannel.update`` is ~150 small numpy calls,
~0.75 ms of Python per link and frame, none of them dominant. Here each step runs once for all links.

What stays per link (``LinkChannel._start`` / ``_finish``, the same code as the per-link model): the
input checks, the scatterers' births and deaths with the draws from the link's own ``rng``
(``pair_seed``), the LiDAR blob tracker (shared by the two directions of a pair while their states and
maps are equal), the LoS and ground-leg blockage; then the fallback cells of a class left empty, the
component weights and the summary. What runs once for all links: the classification, the LoS and
ground geometry, DBSCAN (pairs only inside a link), cluster centroids and tracked velocities, twin
clusters and their paths, delays, Dopplers, powers and their normalisation, the fallback paths,
phases and gains.

Equality with the per-link model: every vectorised step does the per-link arithmetic element by
element in the same order, the normalising sums are ``np.bincount`` (sequential in path order, as
per link), and the scalar steps are the per-link code. So the results are bit-identical to
``LinkChannel.update`` (tests/test_channel_batch.py checks whole sequences of real frames).
"""
from __future__ import annotations

import numpy as np

from somv2v import C

from . import cir
from .api import ChannelResult, LinkChannel
from .clusters import _hash, cluster_labels, expand_twins, zip_blocks
from .errors import ChannelInputError
from .scatterers import BLOCK, DYNAMIC, FEAT_N, LABEL_N, STATIC, UNKNOWN, _SUB_A, _SUB_B, _fallback_cells



class ChannelBatch:
    """The LinkChannels of one worker, updated together. ``update(frames)``: one entry per channel,
    the arguments of ``LinkChannel.update`` or None (no frame for that link); returns, per channel,
    its ChannelResult, the ChannelInputError its input raised (that link only: the others go on),
    or None."""

    def __init__(self, channels):
        self.channels = list(channels)

    def update(self, frames) -> list:
        if len(frames) != len(self.channels):
            raise ValueError(f"{len(frames)} frames for {len(self.channels)} channels")
        todo = [(i, ch, fr) for i, (ch, fr) in enumerate(zip(self.channels, frames)) if fr is not None]
        out = [None] * len(self.channels)
        for (i, _, _), r in zip(todo, update_links([(ch, fr) for _, ch, fr in todo])):
            out[i] = r
        return out


def update_links(items) -> list:
    """items: [(LinkChannel, (t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel))].
    Returns per item its ChannelResult or its ChannelInputError. A channel listed more than once is
    updated in list order (in successive rounds); channels with other parameters or carrier go in a
    batch of their own."""
    out = [None] * len(items)
    pending = list(range(len(items)))
    while pending:
        seen, now, later = set(), {}, []
        for i in pending:
            ch = items[i][0]
            if id(ch) in seen:
                later.append(i)
                continue
            seen.add(id(ch))
            now.setdefault((id(ch.params), ch.fc), []).append(i)
        for group in now.values():
            for i, r in zip(group, _update_round([items[i] for i in group])):
                out[i] = r
        pending = later
    return out


def _update_round(items) -> list:
    """One round: every channel at most once, all with the same parameters."""
    out = [None] * len(items)
    live, frames, starts = [], [], []
    for i, (ch, args) in enumerate(items):
        try:
            starts.append(ch._start(*args))
        except ChannelInputError as exc:   # that link's input only; its state is untouched
            out[i] = exc
            continue
        live.append(i)
    if live:
        classes = _classify(starts, items[live[0]][0].params.h_th_m)
        los, ground = _los_ground(starts, items[live[0]][0].lam)
        frames = [items[i][0]._finish(st, cls, z, False, lo, gr)
                  for i, st, (cls, z), lo, gr in zip(live, starts, classes, los, ground)]
    _track([items[i][0].tracker for i in live], frames)
    if live:
        for i, r in zip(live, _paths([items[i][0] for i in live], frames)):
            out[i] = r
    return out


def _los_ground(sts, lam):
    """cir.los and cir.ground of every link at once: the same operations in the same order (cir's
    plain-float forms), as Python floats; the ground point as an array."""
    tx, rx = np.array([st.tx for st in sts]), np.array([st.rx for st in sts])
    vt, vr = np.array([st.vt for st in sts]), np.array([st.vr for st in sts])
    d = rx - tx
    v = vt - vr
    dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    proj = (d[:, 0] * v[:, 0] + d[:, 1] * v[:, 1] + d[:, 2] * v[:, 2]) / np.maximum(dist, 1e-9)
    zt, zr = np.maximum(tx[:, 2], 1e-3), np.maximum(rx[:, 2], 1e-3)
    s = zt / (zt + zr)
    g = np.zeros_like(tx)
    g[:, 0] = tx[:, 0] + (rx[:, 0] - tx[:, 0]) * s
    g[:, 1] = tx[:, 1] + (rx[:, 1] - tx[:, 1]) * s
    ends = []
    for a, va in ((tx, vt), (rx, vr)):
        e = np.stack([g[:, 0] - a[:, 0], g[:, 1] - a[:, 1], -a[:, 2]], 1)
        n = np.sqrt(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2])
        ends.append(((e[:, 0] * va[:, 0] + e[:, 1] * va[:, 1] + e[:, 2] * va[:, 2]) / np.maximum(n, 1e-9), n))
    (ft, lt), (fr, lr) = ends
    los = zip((dist / C).tolist(), (proj / lam).tolist(), dist.tolist())
    ground = zip(((lt + lr) / C).tolist(), ((ft + fr) / lam).tolist(), g)
    return list(los), list(ground)


def _classify(sts, h_th) -> list:
    """scatterers.classify of every link's scatterers at once: (class, height) per link. Per link only
    two gathers from its maps: per scatterer the 8x8 block of its label cell (is it known), its
    feature cell, and the 8x8 block of that cell (its nearest occupied cell when it is empty)."""
    n = np.array([st.xy.shape[0] for st in sts], np.int64)
    out = [(np.full(0, UNKNOWN, np.uint8), np.full(0, max(st.z_ant, 0.1))) for st in sts]
    w = np.flatnonzero(n > 0)
    if not w.size:
        return out
    bounds = _excl_cumsum(n[w])
    seg = np.repeat(np.arange(w.size), n[w])
    xy = np.concatenate([sts[l].xy for l in w])
    cells = np.concatenate([sts[l].cells for l in w])
    z_ant = np.array([sts[l].z_ant for l in w])[seg]
    box = np.array([sts[l].box for l in w])
    fx = ((box[:, 2] - box[:, 0]) / FEAT_N)[seg]
    fy = ((box[:, 3] - box[:, 1]) / FEAT_N)[seg]
    a = np.minimum(np.maximum(((xy[:, 0] - box[seg, 0]) / fx).astype(np.int64), 0), FEAT_N - 1)
    b = np.minimum(np.maximum(((xy[:, 1] - box[seg, 1]) / fy).astype(np.int64), 0), FEAT_N - 1)
    li, lj = (cells // LABEL_N) * BLOCK, (cells % LABEL_N) * BLOCK
    bi, bj = (a // BLOCK) * BLOCK, (b // BLOCK) * BLOCK
    ga, gb = bi[:, None] + _SUB_A[None, :], bj[:, None] + _SUB_B[None, :]
    idx = np.concatenate([(li[:, None] + _SUB_A) * FEAT_N + (lj[:, None] + _SUB_B), (a * FEAT_N + b)[:, None],
                          ga * FEAT_N + gb], 1)
    D = np.empty(idx.shape, np.float32)
    H = np.empty(idx.shape, np.float32)
    for j, l in enumerate(w):
        f = sts[l].fmaps
        s = slice(bounds[j], bounds[j + 1])
        D[s] = f[0].reshape(-1)[idx[s]]
        H[s] = f[1].reshape(-1)[idx[s]]
    nb = BLOCK * BLOCK
    known = (D[:, :nb] > 0).any(axis=1)
    cls = np.full(xy.shape[0], UNKNOWN, np.uint8)
    z = np.maximum(z_ant, 0.1)
    if known.any():
        h = H[:, nb].astype(np.float64)
        e = np.flatnonzero(known & ~(D[:, nb] > 0))
        if e.size:
            # nearest occupied feature cell of the same 8x8 block
            da = (ga[e] - a[e, None]) * fx[e, None]
            db = (gb[e] - b[e, None]) * fy[e, None]
            d2 = np.where(D[e, nb + 1:] > 0, da * da + db * db, np.inf)
            h[e] = H[e, nb + 1 + d2.argmin(axis=1)]
        cls[known] = np.where(h[known] < h_th, DYNAMIC, STATIC)
        z[known] = np.maximum(np.minimum(h[known], z_ant[known]), 0.1)
    for j, l in enumerate(w):
        out[l] = (cls[bounds[j]:bounds[j + 1]].copy(), z[bounds[j]:bounds[j + 1]].copy())
    return out


def _track(trackers, frs) -> None:
    """BlobTracker.update of every link. The two directions of a pair see the same LiDAR maps (scar
    computes them once): a tracker in the same state (token) as one already updated this frame, with
    equal time, box and maps, takes a copy of its new state instead of computing it again."""
    done = {}
    for tr, f in zip(trackers, frs):
        key = (tr.token, tr.h_th, tr.v_max, tr.history_s, tr.min_frames, f.t, f.box.tobytes())
        for other, fm in done.get(key, ()):
            if np.array_equal(fm[0], f.fmaps[0]) and np.array_equal(fm[1], f.fmaps[1]):
                tr.copy_from(other)
                break
        else:
            tr.update(f.t, f.fmaps, f.box)
            done.setdefault(key, []).append((tr, f.fmaps))


def _excl_cumsum(n):
    c = np.zeros(len(n) + 1, np.int64)
    np.cumsum(n, out=c[1:])
    return c


def _paths(chans: list[LinkChannel], frs: list) -> list[ChannelResult]:
    """LinkChannel._paths for every link at once (see the module doc)."""
    p = chans[0].params
    lam = chans[0].lam
    L = len(chans)
    TX = np.array([f.tx for f in frs])
    RX = np.array([f.rx for f in frs])
    VT = np.array([f.vt for f in frs])
    VR = np.array([f.vr for f in frs])
    TAUL = np.array([f.tau_l for f in frs])
    FL = np.array([f.f_l for f in frs])
    seeds = np.array([ch.seed for ch in chans], np.int64)
    gates = np.array([max(f.dx, f.dy) for f in frs])
    trackers = [ch.tracker for ch in chans]

    # ---- the grouped scatterers of all links, link after link ----------------------------------
    idxs = [np.flatnonzero(f.grp >= 0) for f in frs]
    n = np.array([i.size for i in idxs], np.int64)
    N = int(n.sum())
    seg = np.repeat(np.arange(L), n)
    present = np.zeros((L, 3), bool)
    present[:, 0] = [not f.gr_blocked for f in frs]
    labs = [None] * L
    if N:
        # every scatterer is grouped unless unknown ones are left out: then no gather is needed
        whole = [i.size == f.grp.size for f, i in zip(frs, idxs)]

        def gather(name):
            return np.concatenate([getattr(ch, name) if w else getattr(ch, name)[i]
                                   for ch, i, w in zip(chans, idxs, whole)])
        pos = gather("pos")
        g = np.concatenate([f.grp if w else f.grp[i] for f, i, w in zip(frs, idxs, whole)])
        pid = gather("ids")
        # one DBSCAN for both classes of a link: the classes are moved 1e7 m apart as per link
        xy = pos[:, :2].copy()
        xy[:, 0] += 1e7 * g
        lab, k = _cluster_labels(xy, seg, n, np.array([f.eps for f in frs]), p.dbscan_min_samples)
        coff = _excl_cumsum(k)
        K = int(coff[-1])
        G = coff[:-1][seg] + lab                     # cluster index over all links
        clink = np.repeat(np.arange(L), k)
        cnt = np.bincount(G, minlength=K)
        cgrp = np.zeros(K, np.int64)
        cgrp[G] = g
        dyn_c = np.flatnonzero(cgrp == 1)
        vel = np.zeros((N, 3))
        if dyn_c.size:
            cen = np.stack([np.bincount(G, weights=pos[:, c], minlength=K) for c in range(2)], 1) / cnt[:, None]
            vcl = np.zeros((K, 3))
            vcl[dyn_c] = _velocity_at(trackers, cen[dyn_c], clink[dyn_c], gates, p.v_dyn_default)
            vel = vcl[G]
            # the scatterers keep their velocity (the next frame predicts their positions with it)
            starts = _excl_cumsum(n)
            for l in np.unique(clink[dyn_c]):
                chans[l].vel[idxs[l]] = vel[starts[l]:starts[l + 1]]
        for l, (s0, s1) in enumerate(zip(_excl_cumsum(n)[:-1], _excl_cumsum(n)[1:])):
            labs[l] = lab[s0:s1]
        a, b, pr, plink = _twin_paths(pos, pid, G, clink, K, cgrp, TX, RX, seeds, L)
        pg = g[pr]
        u_v = gather("u_v")
        rho = gather("rho_n")
        tau_v = np.where(a == b, 0.0, p.tau_virtual_mean_s * u_v[pr])
        tau, fd = cir.nlos(TX[plink], RX[plink], VT[plink], VR[plink], pos[a], pos[b], vel[a], vel[b], tau_v, lam)
        tau, fd = _causal(tau, fd, TAUL[plink], FL[plink])
        chi = np.where(pg == 1, p.chi_d, p.chi_s)
        nu = np.where(pg == 1, p.nu_d, p.nu_s)
        sig = np.where(pg == 1, p.sigma_rho_d_db, p.sigma_rho_s_db)
        pw = cir.nlos_power(tau, sig * rho[pr], chi, nu)
        cls_of = plink * 2 + pg
        tot = np.bincount(cls_of, weights=pw, minlength=2 * L)
        present[:, 1:] = tot.reshape(L, 2) > 0
        rel = pw / np.where(tot[cls_of] > 0, tot[cls_of], 1.0)
        kind_n = np.where(pg == 1, cir.KIND_DYNAMIC, cir.KIND_STATIC).astype(np.uint8)
        ph_n = gather("phase0")[pr]
        born_n = gather("born")[pr]
    else:
        plink = pg = np.zeros(0, np.int64)
        rel = tau = fd = ph_n = born_n = np.zeros(0)
        kind_n = np.zeros(0, np.uint8)

    # ---- fallback scatterers for a class with a positive share and no path ----------------------
    thetas = [p.thetas(f.dist, f.blocked) for f in frs]
    fb = _fallback(chans, frs, thetas, present, trackers, TX, RX, VT, VR, TAUL, FL, seeds, gates, lam)
    if fb is not None:
        fl, fc_, rel_f, tf, ff, phf = fb
        plink = np.concatenate([plink, fl])
        pg = np.concatenate([pg, fc_])
        rel = np.concatenate([rel, rel_f])
        tau = np.concatenate([tau, tf])
        fd = np.concatenate([fd, ff])
        ph_n = np.concatenate([ph_n, phf])
        born_n = np.concatenate([born_n, np.full(tf.size, -np.inf)])
        kind_n = np.concatenate([kind_n, np.where(fc_ == 1, cir.KIND_DYNAMIC, cir.KIND_STATIC).astype(np.uint8)])
        o = np.argsort(plink, kind="stable")       # link after link: the NLoS paths, then the fallback ones
        plink, pg, rel, tau, fd, ph_n, born_n, kind_n = (x[o] for x in (plink, pg, rel, tau, fd, ph_n, born_n, kind_n))

    # ---- weights (per link, the per-link code), then every link's paths in one pass --------------
    W = np.empty((L, 4))
    scale = np.empty(L)
    for l, (ch, f) in enumerate(zip(chans, frs)):
        W[l], scale[l] = ch._weights(f, thetas[l], list(present[l]))
    m = np.bincount(plink, minlength=L)
    start = _excl_cumsum(m + 2)                    # link l's paths: [start[l], start[l + 1])
    T = int(start[-1])
    first = start[:-1]
    at = first[plink] + 2 + (np.arange(plink.size) - _excl_cumsum(m)[:-1][plink])
    power = np.empty(T)
    delay = np.empty(T)
    dop = np.empty(T)
    ph0 = np.empty(T)
    kind = np.empty(T, np.uint8)
    born = np.empty(T)
    power[first], power[first + 1], power[at] = W[:, 0] * scale, W[:, 1] * scale, rel * W[plink, 2 + pg] * scale[plink]
    delay[first], delay[first + 1], delay[at] = TAUL, [f.tau_g for f in frs], tau
    dop[first], dop[first + 1], dop[at] = FL, [f.f_g for f in frs], fd
    ph0[first], ph0[first + 1], ph0[at] = [ch._los_phase0 for ch in chans], [ch._gr_phase0 for ch in chans], ph_n
    kind[first], kind[first + 1], kind[at] = cir.KIND_LOS, cir.KIND_GROUND, kind_n
    born[first], born[first + 1], born[at] = -np.inf, -np.inf, born_n
    phase = cir.path_phase(ph0, delay, chans[0].fc)
    gain = (np.sqrt(power) * np.exp(1j * phase)).astype(np.complex64)

    out = []
    for l, (ch, f) in enumerate(zip(chans, frs)):
        clus = np.full(ch.pos.shape[0], -1, np.int32)
        if labs[l] is not None:
            clus[idxs[l]] = labs[l]
        s = slice(start[l], start[l + 1])
        out.append(ch._result(f, delay[s], gain[s], dop[s], kind[s], born[s], clus))
    return out


def _causal(tau, fd, tau_l, f_l):
    """LinkChannel._causal with the LoS delay and Doppler of each path's link."""
    late = tau < tau_l
    if np.any(late):
        tau = np.where(late, tau_l, tau)
        fd = np.where(late, f_l, fd)
    return tau, fd


def _cluster_labels(xy, seg, n, eps, min_samples):
    """clusters.cluster_labels of each link's points (links contiguous in ``seg``, ``n`` points each,
    radius ``eps`` per link). Returns (labels local to the link [N], clusters per link [L])."""
    N, L = xy.shape[0], n.size
    starts = _excl_cumsum(n)
    if min_samples > 2:   # core and border points: the per-link DBSCAN (not vectorised)
        lab = np.concatenate([cluster_labels(xy[s0:s1], eps[l], min_samples) if s1 > s0 else np.zeros(0, np.int64)
                              for l, (s0, s1) in enumerate(zip(starts[:-1], starts[1:]))])
        k = np.array([int(lab[s0:s1].max()) + 1 if s1 > s0 else 0 for s0, s1 in zip(starts[:-1], starts[1:])], np.int64)
        return lab, k
    # every point with a neighbour is core: clusters = connected components of the eps-graph, noise =
    # the isolated points (dbscan.dbscan). The pairs are those inside a link only.
    rows = np.repeat(np.arange(N), n[seg])
    row_start = _excl_cumsum(n[seg])
    cols = starts[seg[rows]] + (np.arange(rows.size) - row_start[:-1][rows])
    dx = xy[rows, 0] - xy[cols, 0]
    dy = xy[rows, 1] - xy[cols, 1]
    e = eps[seg[rows]]
    nb = dx * dx + dy * dy <= e * e
    r, c = rows[nb], cols[nb]
    iso = np.bincount(r, minlength=N) < min_samples
    # component of each point = its lowest point (dbscan._components): the minimum over the neighbours,
    # with pointer jumping, until nothing changes. Every point is its own neighbour (d2 = 0), so every
    # row of the (row-sorted) pairs is there; scipy's connected_components cost ~0.8 ms in checks.
    row_first = np.searchsorted(r, np.arange(N))
    comp = np.arange(N)
    while True:
        new = np.minimum.reduceat(comp[c], row_first)
        new = new[new]
        if np.array_equal(new, comp):
            break
        comp = new
    lab = np.empty(N, np.int64)
    ni = ~iso
    kn = np.zeros(L, np.int64)
    if ni.any():
        uc, rank = np.unique(comp[ni], return_inverse=True)
        comp_link = np.empty(int(comp.max()) + 1, np.int64)
        comp_link[comp] = seg
        kn = np.bincount(comp_link[uc], minlength=L)
        lab[ni] = rank.reshape(-1) - _excl_cumsum(kn)[:-1][seg[ni]]
    ii = np.flatnonzero(iso)
    if ii.size:   # noise points: clusters of their own, after the link's clusters, in point order
        sl = seg[ii]
        lab[ii] = kn[sl] + np.arange(ii.size) - np.searchsorted(sl, sl)
    return lab, kn + np.bincount(seg[ii], minlength=L)


def _velocity_at(trackers, xy, qlink, gates, fallback):
    """BlobTracker.velocity_at for points xy [Q,2] of links qlink, each against its own link's tracks:
    the same distances (sqrt(dx*dx + dy*dy), as np.linalg.norm), the first nearest track, the gate."""
    out = np.tile(np.asarray(fallback, np.float64), (xy.shape[0], 1))
    if xy.shape[0] == 0:
        return out
    links = np.unique(qlink)
    cs, vs, nc = [], [], np.zeros(int(links[-1]) + 1, np.int64)
    for l in links:
        tr = trackers[l]
        if tr.tracked.any():
            cs.append(tr.centroids[tr.tracked])
            vs.append(tr.velocities[tr.tracked])
            nc[l] = cs[-1].shape[0]
    if not cs:
        return out
    c, v = np.concatenate(cs), np.concatenate(vs)
    c0 = _excl_cumsum(nc)
    q = np.flatnonzero(nc[qlink] > 0)            # queries whose link has tracks (the others: fallback)
    per = nc[qlink[q]]
    rows = np.repeat(np.arange(q.size), per)
    rs = _excl_cumsum(per)
    cols = c0[qlink[q]][rows] + (np.arange(rows.size) - rs[:-1][rows])
    dx = xy[q[rows], 0] - c[cols, 0]
    dy = xy[q[rows], 1] - c[cols, 1]
    d = np.sqrt(dx * dx + dy * dy)
    dmin = np.minimum.reduceat(d, rs[:-1])
    hit = np.flatnonzero(d == dmin[rows])
    first = hit[np.concatenate([[True], rows[hit[1:]] != rows[hit[:-1]]])]   # the first nearest track of each query
    ok = dmin <= gates[qlink[q]]
    out[q[ok], :2] = v[cols[first[ok]]]
    out[q[ok], 2] = 0.0
    return out


def _twin_paths(pos, ids, G, clink, K, cgrp, TX, RX, seeds, L):
    """clusters.twin_paths of every link at once (clusters numbered over all links, G). Returns the
    paths' (first, last, primary) scatterers and their link, link after link."""
    order = np.lexsort((ids, G))                  # members by id inside each cluster
    lab_sorted = G[order]
    starts = np.searchsorted(lab_sorted, np.arange(K))
    ends = np.searchsorted(lab_sorted, np.arange(K), side="right")
    cnt = np.bincount(G, minlength=K).astype(np.float64)
    cen = np.stack([np.bincount(G, weights=pos[:, c], minlength=K) for c in range(3)], 1) / cnt[:, None]
    dtx = cen - TX[clink]
    drx = cen - RX[clink]
    to_tx = (dtx * dtx).sum(axis=1) <= (drx * drx).sum(axis=1)
    key = _hash(ids[order[starts]], seeds[clink])
    # blocks (link, group, side), four per link: sort by block then key, zip a group's i-th Tx cluster
    # with its i-th Rx cluster, the rest are their own twin
    blk = clink * 4 + cgrp * 2 + (~to_tx).astype(np.int64)
    srt = np.lexsort((key, blk))
    bs = blk[srt]
    first_of = np.searchsorted(bs, np.arange(4 * L))
    cnt_b = np.bincount(blk, minlength=4 * L)
    rank = np.arange(K) - first_of[bs]
    A, B = zip_blocks(srt, bs, rank, cnt_b, first_of)
    o = np.argsort(clink[A], kind="stable")       # per link: its pairs, then its singles (as per link)
    A, B = A[o], B[o]
    first, last, prim, pair = expand_twins(A, B, starts, ends, order, ids)
    return first, last, prim, clink[A[pair]]


def _fallback(chans, frs, thetas, present, trackers, TX, RX, VT, VR, TAUL, FL, seeds, gates, lam):
    """LinkChannel._fallback for every (link, class) that needs it: the cells per link (a compiled scan
    of its maps), their paths at once. Marks the classes it fills in ``present``; returns (link, class,
    relative power, delay, Doppler, phase) of the paths, or None."""
    p = chans[0].params
    if p.fallback_scatterers <= 0:
        return None
    cid, fl, fcl, zs = [], [], [], []
    for l, f in enumerate(frs):
        if f.fmaps is None:
            continue
        for c in (0, 1):
            if present[l, 1 + c] or thetas[l][1 + c] <= 0:
                continue
            # scatterers.fallback_scatterers, whose positions are built below for all links at once
            ci = _fallback_cells(f.fmaps[0], f.fmaps[1], f.box, (f.box[2] - f.box[0]) / FEAT_N,
                                 (f.box[3] - f.box[1]) / FEAT_N, f.tx, f.rx, p.h_th_m, c == 1, p.fallback_scatterers, 3.0)
            if ci.size:
                cid.append(ci)
                fl.append(np.full(ci.size, l))
                fcl.append(np.full(ci.size, c, np.int64))
                zs.append(f.fmaps[1][ci // FEAT_N, ci % FEAT_N])
    if not cid:
        return None
    cid, fl, fcl = np.concatenate(cid), np.concatenate(fl), np.concatenate(fcl)
    ia, ib = cid // FEAT_N, cid % FEAT_N
    box = np.array([f.box for f in frs])[fl]
    fx, fy = (box[:, 2] - box[:, 0]) / FEAT_N, (box[:, 3] - box[:, 1]) / FEAT_N
    z_ant = 0.5 * (TX[fl, 2] + RX[fl, 2])
    pos = np.column_stack([box[:, 0] + (ia + 0.5) * fx, box[:, 1] + (ib + 0.5) * fy,
                           np.maximum(np.minimum(np.concatenate(zs).astype(np.float64), z_ant), 0.1)])
    vel = np.zeros((pos.shape[0], 3))
    dyn = fcl == 1
    if dyn.any():
        vel[dyn] = _velocity_at(trackers, pos[dyn, :2], fl[dyn], gates, p.v_dyn_default)
    tau, fd = cir.nlos(TX[fl], RX[fl], VT[fl], VR[fl], pos, pos, vel, vel, np.zeros(pos.shape[0]), lam)
    h = _hash(cid + (1 << 20) * fcl, seeds[fl])
    u1 = (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)
    tau, fd = _causal(tau, fd, TAUL[fl], FL[fl])
    chi = np.where(dyn, p.chi_d, p.chi_s)
    nu = np.where(dyn, p.nu_d, p.nu_s)
    pwf = cir.nlos_power(tau, 0.0, chi, nu)
    # the sum per (link, class), as pwf.sum() per link: a sequential sum below 8 terms (numpy's
    # pairwise sum adds in order there), else numpy's own sum of the segment
    key = fl * 2 + fcl
    bounds = np.flatnonzero(np.r_[True, key[1:] != key[:-1], True])
    if np.diff(bounds).max() < 8:
        tot = np.bincount(key, weights=pwf, minlength=2 * len(frs))
    else:
        tot = np.zeros(2 * len(frs))
        for s0, s1 in zip(bounds[:-1], bounds[1:]):
            tot[key[s0]] = pwf[s0:s1].sum()
    ok = tot[key] > 0                          # a class whose paths carry no power stays absent
    present[fl[ok], 1 + fcl[ok]] = True
    return fl[ok], fcl[ok], (pwf / np.where(ok, tot[key], 1.0))[ok], tau[ok], fd[ok], (2 * np.pi * u1)[ok]
