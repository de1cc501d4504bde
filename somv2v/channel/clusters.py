"""Clusters, Tx/Rx clusters and twin clusters (paper Sec. IV-B), and LiDAR tracking of dynamic clusters.

* DBSCAN per class; a noise point stays a cluster of its own (every recognised scatterer contributes).
* A cluster whose centroid is nearer Tx is a Tx cluster, otherwise an Rx cluster.
* Twin clusters: Tx and Rx clusters are shuffled by a seeded, *stable* key (a hash of the link seed
  and the oldest scatterer id of the cluster) and zipped, so a cluster that persists keeps its twin
  from frame to frame. Clusters left without a partner are their own twin (a single-bounce path).
* Inside a twin pair (A, B) there are max(|A|, |B|) paths; path i goes Tx -> A[i mod |A|] ... virtual
  link ... B[i mod |B|] -> Rx and takes its random draws from the member of the larger cluster
  (of the older member when both clusters have the same size: symmetric in Tx and Rx).
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from . import map_kernels as _kernels
from .dbscan import dbscan

_MIX = np.uint64(0x9E3779B97F4A7C15)
_STRUCT8 = np.ones((3, 3), bool)


def _hash(ids: np.ndarray, seed) -> np.ndarray:
    """Mix ``ids`` with ``seed`` (one int, or one per id: the batched model's links)."""
    x = (ids.astype(np.uint64) + (np.asarray(seed, np.int64) & 0xFFFFFFFF).astype(np.uint64)) * _MIX
    x ^= x >> np.uint64(31)
    x *= np.uint64(0xBF58476D1CE4E5B9)
    x ^= x >> np.uint64(29)
    return x


def cluster_labels(xy: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """DBSCAN labels with every noise point promoted to its own cluster."""
    lab = dbscan(xy, eps, min_samples)
    noise = lab < 0
    if noise.any():
        lab = lab.copy()
        lab[noise] = lab.max(initial=-1) + 1 + np.arange(int(noise.sum()))
    return lab


def twin_paths(pos, ids, labels, tx, rx, seed, cluster_group=None):
    """Index pairs (first, last, primary) of the NLoS paths of one class.

    pos [N,3], ids [N] (persistent ids), labels [N] cluster labels, cluster_group [K] (twins are
    formed only inside a group: static with static, dynamic with dynamic). Returns three int arrays of
    equal length: the Tx-side scatterer, the Rx-side scatterer, and the scatterer whose random
    draws the path uses."""
    n = pos.shape[0]
    if n == 0:
        z = np.zeros(0, np.int64)
        return z, z, z
    k = int(labels.max()) + 1
    order = np.lexsort((ids, labels))           # members sorted by id inside each cluster
    lab_sorted = labels[order]
    starts = np.searchsorted(lab_sorted, np.arange(k))
    ends = np.searchsorted(lab_sorted, np.arange(k), side="right")
    cnt = np.bincount(labels, minlength=k).astype(np.float64)
    cen = np.stack([np.bincount(labels, weights=pos[:, c], minlength=k) for c in range(3)], 1) / cnt[:, None]
    dtx = cen - tx
    drx = cen - rx
    to_tx = (dtx * dtx).sum(axis=1) <= (drx * drx).sum(axis=1)
    key = _hash(ids[order[starts]], seed)       # oldest member's id, hashed with the link seed
    grp = np.zeros(k, np.int64) if cluster_group is None else np.asarray(cluster_group)
    # seeded shuffle inside each (group, side): sort by (group, side, key); zip the i-th Tx cluster
    # of a group with its i-th Rx cluster; the rest are their own twin
    side = (~to_tx).astype(np.int64)
    blk = grp * 2 + side
    srt = np.lexsort((key, blk))
    bs = blk[srt]
    nblk = int(blk.max()) + 1 if k else 0
    first_of = np.searchsorted(bs, np.arange(nblk + (nblk % 2)))
    cnt_b = np.bincount(blk, minlength=nblk + (nblk % 2))
    rank = np.arange(k) - first_of[bs]
    A, B = zip_blocks(srt, bs, rank, cnt_b, first_of)
    first, last, prim, _ = expand_twins(A, B, starts, ends, order, ids)
    return first, last, prim


def zip_blocks(srt, bs, rank, cnt_b, first_of):
    """Twin clusters (A, B): block 2g's (a group's Tx side) i-th cluster with block 2g+1's (its Rx
    side) i-th; the clusters left over are their own twin. ``srt`` the clusters sorted by block and
    key, ``bs`` their blocks, ``rank`` their rank in it, ``cnt_b`` / ``first_of`` per block."""
    g_s = bs // 2
    m = np.minimum(cnt_b[0::2], cnt_b[1::2])           # pairs per group
    is_tx = (bs % 2) == 0
    paired_tx = is_tx & (rank < m[g_s])
    A_p = srt[paired_tx]
    B_p = srt[first_of[2 * g_s[paired_tx] + 1] + rank[paired_tx]]
    single = srt[~paired_tx & (is_tx | (rank >= m[g_s]))]
    return np.concatenate([A_p, single]), np.concatenate([B_p, single])


def expand_twins(A, B, starts, ends, order, ids):
    """The paths of twin clusters A[j], B[j]: max(|A|, |B|) of them (|A| for a self-twin), pairing
    members cyclically. Returns (first, last, primary, j of each path); ``order[starts[c]:ends[c]]``
    are cluster c's members."""
    na = (ends - starts)[A]
    nbm = (ends - starts)[B]
    npath = np.where(A == B, na, np.maximum(na, nbm))
    pair = np.repeat(np.arange(A.size), npath)
    off = np.concatenate([[0], np.cumsum(npath)[:-1]])
    i = np.arange(pair.size) - off[pair]
    first = order[starts[A[pair]] + i % na[pair]]
    last = order[starts[B[pair]] + i % nbm[pair]]
    # draws from the larger cluster's member; on a tie from the older (lower id) member, so that the
    # reversed link (Tx and Rx swapped: A and B swap) picks the same draws (reciprocity, issue 11)
    tie_first = ids[first] <= ids[last]
    prim = np.where(na[pair] > nbm[pair], first, np.where(na[pair] < nbm[pair], last, np.where(tie_first, first, last)))
    return first, last, prim, pair


class BlobTracker:
    """Velocities of dynamic objects from consecutive LiDAR feature maps.

    Dynamic LiDAR evidence = occupied feature cells with max height below h_th; its 8-connected
    blobs are matched frame to frame by nearest centroid (gate v_max*dt + one feature cell) into
    tracks. A track's velocity is the least-squares slope of its centroid over the last
    ``history_s`` (at least ``min_frames`` frames), at most v_max: one 10 Hz step moves a 1 m/s car by 0.1 m,
    far less than a feature cell (~1-2 m), so a two-frame difference would be mostly noise.
    A dynamic scatterer cluster takes the velocity of the nearest tracked blob within ``gate_m`` of
    its centroid, else the fallback parameter (a new cluster)."""

    def __init__(self, h_th: float, v_max: float, history_s: float = 1.0, min_frames: int = 4):
        self.h_th = h_th
        self.v_max = v_max
        self.history_s = history_s
        self.min_frames = min_frames
        self._tracks: list[dict] = []
        self._t = None
        self.centroids = np.zeros((0, 2))
        self.velocities = np.zeros((0, 2))
        self.tracked = np.zeros(0, bool)
        # names the state: None while fresh, a new token after each update, shared by copy_from. Two
        # trackers with the same token and parameters are in the same state (somv2v/channel/batch.py
        # updates one of them and copies it to the other when their inputs are equal too)
        self.token = None

    def update(self, t: float, feature_maps: np.ndarray, box) -> None:
        dens, height = feature_maps[0], feature_maps[1]
        fx = (box[2] - box[0]) / dens.shape[0]
        fy = (box[3] - box[1]) / dens.shape[1]
        if _kernels.AVAILABLE:   # the same blobs and sums, compiled (somv2v/channel/map_kernels.py)
            k, sums = _kernels.blob_centroid_sums(dens, height, self.h_th)
            cnt, si, sj = sums[:, 0], sums[:, 1], sums[:, 2]
        else:
            mask = (dens > 0) & (height < self.h_th)
            lab, k = ndimage.label(mask, structure=_STRUCT8)
            if k:
                ii, jj = np.nonzero(mask)
                l = lab[ii, jj] - 1
                cnt = np.bincount(l, minlength=k)
                si, sj = np.bincount(l, weights=ii, minlength=k), np.bincount(l, weights=jj, minlength=k)
        if k:
            cen = np.stack([box[0] + (si / cnt + 0.5) * fx, box[1] + (sj / cnt + 0.5) * fy], 1)
        else:
            cen = np.zeros((0, 2))
        dt = (t - self._t) if self._t is not None else None
        if dt is None or not (0 < dt <= 1.0):
            self._tracks = []
        tracks = self._tracks
        assign = [-1] * cen.shape[0]
        if tracks and cen.shape[0]:
            last = np.array([tr["pts"][-1][1:] for tr in tracks])
            dd = cen[:, None, :] - last[None, :, :]
            d = np.sqrt((dd * dd).sum(axis=2))
            gate = self.v_max * dt + max(fx, fy)
            used = set()
            # greedy, nearest first; plain Python values (the same floats) are cheaper to walk than numpy's
            dl, ncol = d.ravel().tolist(), d.shape[1]
            for flat in np.argsort(d, axis=None).tolist():
                if dl[flat] > gate:
                    break
                i, j = divmod(flat, ncol)
                if assign[i] >= 0 or j in used:
                    continue
                assign[i] = j
                used.add(j)
        new_tracks = []
        vel = np.zeros_like(cen)
        tracked = np.zeros(cen.shape[0], bool)
        rows, vals = [], []
        cl = cen.tolist()
        for i, c in enumerate(cl):
            if assign[i] >= 0:
                tr = tracks[assign[i]]
            else:
                tr = {"t0": t, "pts": [], "S": [0.0] * 6}   # sums: n, t, tt, x, tx, y ... see below
            # running least-squares sums over the window (times relative to the track's start)
            tt = t - tr["t0"]
            tr["pts"].append((tt, c[0], c[1]))
            S = tr["S"]
            S[0] += 1.0; S[1] += tt; S[2] += tt * tt; S[3] += c[0]; S[4] += tt * c[0]; S[5] += c[1]
            tr.setdefault("ty", 0.0)
            tr["ty"] += tt * c[1]
            while tt - tr["pts"][0][0] > self.history_s + 1e-9:
                ot, ox, oy = tr["pts"].pop(0)
                S[0] -= 1.0; S[1] -= ot; S[2] -= ot * ot; S[3] -= ox; S[4] -= ot * ox; S[5] -= oy
                tr["ty"] -= ot * oy
            new_tracks.append(tr)
            n_, st, stt, sx, stx, sy = S
            if n_ >= self.min_frames:
                den = n_ * stt - st * st
                if den > 1e-12:
                    rows.append(i)
                    vals.append(((n_ * stx - st * sx) / den, (n_ * tr["ty"] - st * sy) / den))
        if rows:
            vel[rows] = vals
            # no faster than the gate's v_max: a parked car's blob that grew by a cell a frame (out of occlusion)
            # was tracked at 6.25 m/s with a 4.5 m/s gate, and at 75 m/s on the 15 m cells of a 1.2 km box (a
            # channel review, 31st session); its direction is kept
            sp = np.hypot(vel[rows, 0], vel[rows, 1])
            fast = sp > self.v_max
            if fast.any():
                vel[np.asarray(rows)[fast]] *= (self.v_max / sp[fast])[:, None]
            tracked[rows] = True
        self._tracks = new_tracks
        self._t = t
        self.centroids, self.velocities, self.tracked = cen, vel, tracked
        self.token = object()

    def copy_from(self, other: "BlobTracker") -> None:
        """Take other's state (its arrays are replaced, never changed in place, by update: shared)."""
        self._tracks = [{"t0": tr["t0"], "pts": list(tr["pts"]), "S": list(tr["S"]), "ty": tr["ty"]}
                        for tr in other._tracks]
        self._t = other._t
        self.centroids, self.velocities, self.tracked = other.centroids, other.velocities, other.tracked
        self.token = other.token

    def velocity_at(self, xy: np.ndarray, gate_m: float, fallback) -> np.ndarray:
        """Velocity [K,3] for cluster centroids xy [K,2]."""
        out = np.tile(np.asarray(fallback, np.float64), (xy.shape[0], 1))
        if xy.shape[0] == 0 or not self.tracked.any():
            return out
        c = self.centroids[self.tracked]
        v = self.velocities[self.tracked]
        d = np.linalg.norm(xy[:, None, :] - c[None, :, :], axis=2)
        j = d.argmin(axis=1)
        ok = d[np.arange(xy.shape[0]), j] <= gate_m
        out[ok, :2] = v[j[ok]]
        out[ok, 2] = 0.0
        return out
