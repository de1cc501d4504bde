"""Compiled forms of the channel model's tests on the LiDAR feature maps (numba, GIL-free), used
when numba is installed: LoS / ground-leg blockage and the fallback-scatterer candidates.

Why: each of these was ~20 small numpy calls on a few hundred cells, ~0.1-0.3 ms per call in
Python overhead, called 3-4 times per link and frame: a third of the channel model's time
(issue 13). The kernels do the same arithmetic in the same order (no fastmath), so their results
equal the numpy forms in scatterers.py exactly (tests/test_channel_kernels.py checks them on
real and random maps). The scalar set-up (segment length, sample count) stays in Python.

The kernels are used once ``warm_up()`` has compiled them (or loaded them from numba's cache):
until then, and without numba, the callers use the numpy forms. A node calls
``warm_up(background=True)`` so that it serves its first frames at once, on numpy, instead of
waiting ~1 s for numba (a respawned node is back that much sooner).
"""
from __future__ import annotations

import math
import threading

import numpy as np

AVAILABLE = False   # True once warm_up() has the compiled kernels ready
_LOCK = threading.Lock()


def _segment_hits(dens, height, box0, box1, fx, fy, ax, ay, az, dx, dy, dz, start, stop, n):
    """Any sample of the segment a + s d (s = linspace(start, stop, n), numpy's formula) on an
    occupied feature cell whose max height reaches the segment's height there."""
    g0, g1 = dens.shape
    step = (stop - start) / (n - 1) if n > 1 else 0.0
    for k in range(n):
        if k == n - 1 and n > 1:
            s = stop
        elif step == 0.0:
            s = (k / (n - 1)) * (stop - start) + start if n > 1 else start
        else:
            s = k * step + start
        px = ax + s * dx
        py = ay + s * dy
        pz = az + s * dz
        ia = math.floor((px - box0) / fx)
        ib = math.floor((py - box1) / fy)
        if ia < 0 or ia >= g0 or ib < 0 or ib >= g1:
            continue
        if dens[ia, ib] > 0 and height[ia, ib] >= pz:
            return True
    return False


def _fallback_candidates(dens, height, box0, box1, fx, fy, tx0, tx1, rx0, rx1, h_th, dynamic, clear_m, n, out):
    """The n occupied cells of the class (height < h_th dynamic, >= h_th static) farther than clear_m
    from both antennas with the smallest excess |Tx-s| + |s-Rx| (ties: the lower flat cell id);
    writes their flat ids to out[:k] in that order and returns k."""
    g0, g1 = dens.shape
    best_key = np.full(n, np.inf)
    best_id = np.full(n, -1, np.int64)
    k = 0
    for ia in range(g0):
        for ib in range(g1):
            if not dens[ia, ib] > 0:
                continue
            h = height[ia, ib]
            if dynamic:
                if not h < h_th:
                    continue
            elif not h >= h_th:
                continue
            x = box0 + (ia + 0.5) * fx
            y = box1 + (ib + 0.5) * fy
            dt = math.hypot(x - tx0, y - tx1)
            dr = math.hypot(x - rx0, y - rx1)
            if not (dt > clear_m and dr > clear_m):
                continue
            key = dt + dr
            cid = ia * g1 + ib
            # insertion into the sorted best list (cells come in increasing id, so a tie stays behind)
            if k < n:
                j = k
                k += 1
            elif key < best_key[n - 1]:
                j = n - 1
            else:
                continue
            while j > 0 and best_key[j - 1] > key:
                best_key[j] = best_key[j - 1]
                best_id[j] = best_id[j - 1]
                j -= 1
            best_key[j] = key
            best_id[j] = cid
    for i in range(k):
        out[i] = best_id[i]
    return k



def segment_hits(dens, height, box, fx, fy, a, d, start, stop, n) -> bool:
    return bool(_segment_hits(dens, height, float(box[0]), float(box[1]), fx, fy, float(a[0]), float(a[1]),
                              float(a[2]), float(d[0]), float(d[1]), float(d[2]), float(start), float(stop), int(n)))


def fallback_candidates(dens, height, box, fx, fy, tx, rx, h_th, dynamic, clear_m, n) -> np.ndarray:
    out = np.empty(max(n, 0), np.int64)
    k = _fallback_candidates(dens, height, float(box[0]), float(box[1]), fx, fy, float(tx[0]), float(tx[1]),
                             float(rx[0]), float(rx[1]), float(h_th), bool(dynamic), float(clear_m), int(n), out)
    return out[:k]


def _blob_sums(dens, height, h_th, lab, stack, sums):
    """8-connected blobs of the dynamic LiDAR evidence (occupied cells lower than h_th), numbered
    1.. in raster order of their first cell as scipy.ndimage.label numbers them; for each blob its
    cell count and the sums of its row and column indices (in raster order). Returns the count."""
    g0, g1 = dens.shape
    k = 0
    for i in range(g0):
        for j in range(g1):
            if lab[i, j] != 0 or not (dens[i, j] > 0 and height[i, j] < h_th):
                continue
            k += 1
            lab[i, j] = k
            top = 0
            stack[0, 0] = i
            stack[0, 1] = j
            top = 1
            while top > 0:
                top -= 1
                a = stack[top, 0]
                b = stack[top, 1]
                for da in range(-1, 2):
                    for db in range(-1, 2):
                        x = a + da
                        y = b + db
                        if x < 0 or x >= g0 or y < 0 or y >= g1 or lab[x, y] != 0:
                            continue
                        if dens[x, y] > 0 and height[x, y] < h_th:
                            lab[x, y] = k
                            stack[top, 0] = x
                            stack[top, 1] = y
                            top += 1
    for i in range(g0):          # the sums in raster order, as np.bincount over np.nonzero's cells
        for j in range(g1):
            l = lab[i, j]
            if l > 0:
                sums[l - 1, 0] += 1.0
                sums[l - 1, 1] += i
                sums[l - 1, 2] += j
    return k



def blob_centroid_sums(dens, height, h_th):
    """(k, sums [k, 3]: cell count, sum of row indices, sum of column indices) of the dynamic blobs."""
    g0, g1 = dens.shape
    lab = np.zeros((g0, g1), np.int64)
    stack = np.empty((g0 * g1, 2), np.int64)
    sums = np.zeros((g0 * g1 // 2 + 1, 3))
    k = _blob_sums(dens, height, np.float32(h_th) if dens.dtype == np.float32 else float(h_th), lab, stack, sums)
    return k, sums[:k]


def warm_up(background: bool = False) -> bool:
    """Compile (or load from numba's cache) every kernel for the types the nodes pass, then switch the
    callers to them; False without numba. background: in a daemon thread (the callers use numpy meanwhile)."""
    from somv2v.jit import compile_once
    return compile_once(_LOCK, lambda: AVAILABLE, _build, "map-kernels-warm-up", background)


def _build(jit) -> None:
    global AVAILABLE, _segment_hits, _fallback_candidates, _blob_sums
    seg, fb, blobs = jit(_segment_hits), jit(_fallback_candidates), jit(_blob_sums)
    lab, stack, sums = np.zeros((80, 80), np.int64), np.empty((6400, 2), np.int64), np.zeros((3201, 3))
    out = np.empty(4, np.int64)
    for writable in (True, False):   # maps decoded from a message are read-only: another signature
        f = np.zeros((3, 80, 80), np.float32)
        f[:2, 40, 40] = 1.0
        f.setflags(write=writable)
        seg(f[0], f[1], 0.0, 0.0, 1.0, 1.0, 10.0, 10.0, 1.5, 60.0, 60.0, 0.0, 0.05, 0.95, 10)
        fb(f[0], f[1], 0.0, 0.0, 1.0, 1.0, 10.0, 10.0, 70.0, 70.0, 2.0, True, 3.0, 4, out)
        blobs(f[0], f[1], np.float32(2.0), lab, stack, sums)
    _segment_hits, _fallback_candidates, _blob_sums = seg, fb, blobs
    AVAILABLE = True
