"""Scatterers from a recognised 10x10 density map (paper Sec. IV-A).

Grid convention (shared with the dataset's labels and features): ``grid[i, j]`` is the cell whose
x range is ``xmin + i*dx .. xmin + (i+1)*dx`` and y range ``ymin + j*dy .. ymin + (j+1)*dy`` of the
box ``(xmin, ymin, xmax, ymax)`` (world metres). The 10x10 label cell (i, j) covers exactly the
8x8 feature cells ``[8i:8i+8, 8j:8j+8]`` of the 80x80 feature maps.

Choices the paper leaves open (see docs/channel.md):
* kappa = round(xi * cell area); scatterers uniform in their cell (x, y).
* class per scatterer: *unknown* when the 8x8 density block under its label cell is all zero;
  otherwise the LiDAR max height of the feature cell under the scatterer, or of the nearest
  occupied feature cell when that one is empty; *dynamic* below h_th, *static* above.
* height z = min(LiDAR height, mean antenna height), at least 0.1 m; unknown scatterers take the
  mean antenna height. A first-order reflection off a wall or a car happens near antenna height,
  and never above the object that reflects.
"""
from __future__ import annotations

import numpy as np

from . import map_kernels as _kernels
from .errors import ChannelInputError

LABEL_N = 10
FEAT_N = 80
BLOCK = FEAT_N // LABEL_N

# same codes as msgs.types.SCAT_* (ScattererMap.scatterer_class)
STATIC, DYNAMIC, UNKNOWN = 0, 1, 2

_SUB_A, _SUB_B = (x.reshape(-1) for x in np.meshgrid(np.arange(BLOCK), np.arange(BLOCK), indexing="ij"))


def check_inputs(density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel):
    """Validate and convert the per-frame inputs; raise ChannelInputError with a clear message."""
    try:
        d = np.asarray(density, dtype=np.float64)
    except (TypeError, ValueError):
        raise ChannelInputError("density map is not numeric") from None
    if d.shape != (LABEL_N, LABEL_N):
        raise ChannelInputError(f"density map must have shape ({LABEL_N}, {LABEL_N}), got {d.shape}")
    if not np.isfinite(d).all():
        raise ChannelInputError(f"density map holds {int(np.sum(~np.isfinite(d)))} NaN/inf value(s)")
    if np.any(d < 0):
        raise ChannelInputError(f"density map holds negative values (min {d.min():.3g})")
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    if b.shape != (4,) or not np.isfinite(b).all() or not (b[2] > b[0] and b[3] > b[1]):
        raise ChannelInputError(f"box must be finite (xmin, ymin, xmax, ymax) with xmax>xmin, ymax>ymin, got {box!r}")
    f = np.asarray(feature_maps)
    if f.shape != (3, FEAT_N, FEAT_N):
        raise ChannelInputError(f"feature maps must have shape (3, {FEAT_N}, {FEAT_N}), got {f.shape}")
    f = f.astype(np.float32, copy=False)
    if not np.isfinite(f[:2]).all():
        raise ChannelInputError("feature maps (density / height) hold NaN/inf values")
    vecs = []
    for name, v in (("tx_pos", tx_pos), ("rx_pos", rx_pos), ("tx_vel", tx_vel), ("rx_vel", rx_vel)):
        a = np.asarray(v, dtype=np.float64).reshape(-1)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ChannelInputError(f"{name} must be 3 finite numbers, got {v!r}")
        vecs.append(a)
    return (d, b, f, *vecs)


def cell_size(box) -> tuple[float, float]:
    return ((box[2] - box[0]) / LABEL_N, (box[3] - box[1]) / LABEL_N)


def counts_from_density(density, box) -> np.ndarray:
    """kappa = round(xi * cell area) per label cell (int array [10, 10])."""
    dx, dy = cell_size(box)
    return np.rint(density * dx * dy).astype(np.int64)


def sample_in_cells(counts, box, rng) -> tuple[np.ndarray, np.ndarray]:
    """``counts[i, j]`` points uniform in each cell; returns (xy [N, 2], flat cell index [N])."""
    flat = counts.reshape(-1)
    cells = np.repeat(np.arange(flat.size), flat)
    dx, dy = cell_size(box)
    u = rng.random((cells.size, 2))
    xy = np.empty((cells.size, 2))
    xy[:, 0] = box[0] + (cells // LABEL_N + u[:, 0]) * dx
    xy[:, 1] = box[1] + (cells % LABEL_N + u[:, 1]) * dy
    return xy, cells


def sample_on_lidar(counts, box, rng, feature_maps) -> tuple[np.ndarray, np.ndarray]:
    """Like ``sample_in_cells``, but inside a label cell each scatterer lands uniformly in one of the
    cell's *occupied* 80x80 feature cells (chosen uniformly), i.e. on a surface the LiDAR saw;
    label cells without LiDAR points fall back to the uniform placement. (Option
    ``placement="lidar"``; the paper's placement is uniform.)"""
    xy, cells = sample_in_cells(counts, box, rng)
    if cells.size == 0:
        return xy, cells
    occ = feature_maps[0] > 0
    a, b = np.nonzero(occ)
    if a.size == 0:
        return xy, cells
    blk = (a // BLOCK) * LABEL_N + (b // BLOCK)
    order = np.argsort(blk, kind="stable")
    a, b, blk = a[order], b[order], blk[order]
    start = np.searchsorted(blk, np.arange(LABEL_N * LABEL_N))
    n_occ = np.bincount(blk, minlength=LABEL_N * LABEL_N)
    has = n_occ[cells] > 0
    if not has.any():
        return xy, cells
    c = cells[has]
    r = np.minimum((rng.random(c.size) * n_occ[c]).astype(np.int64), n_occ[c] - 1)
    k = start[c] + r
    fx = (box[2] - box[0]) / FEAT_N
    fy = (box[3] - box[1]) / FEAT_N
    u = rng.random((c.size, 2))
    xy[has, 0] = box[0] + (a[k] + u[:, 0]) * fx
    xy[has, 1] = box[1] + (b[k] + u[:, 1]) * fy
    return xy, cells


def label_cell_of(xy, box) -> np.ndarray:
    """Flat label-cell index of each point, -1 outside the box."""
    dx, dy = cell_size(box)
    i = np.floor((xy[:, 0] - box[0]) / dx).astype(np.int64)
    j = np.floor((xy[:, 1] - box[1]) / dy).astype(np.int64)
    ok = (i >= 0) & (i < LABEL_N) & (j >= 0) & (j < LABEL_N)
    return np.where(ok, i * LABEL_N + j, -1)


def classify(xy, cells, feature_maps, box, h_th, z_ant) -> tuple[np.ndarray, np.ndarray]:
    """Class (UNKNOWN/STATIC/DYNAMIC, uint8) and height z (m) of each scatterer."""
    n = xy.shape[0]
    cls = np.full(n, UNKNOWN, np.uint8)
    z = np.full(n, max(z_ant, 0.1))
    if n == 0:
        return cls, z
    dens = feature_maps[0]
    height = feature_maps[1]
    occ = dens > 0
    block_occ = occ.reshape(LABEL_N, BLOCK, LABEL_N, BLOCK).any(axis=(1, 3)).reshape(-1)
    known = block_occ[cells]
    if not known.any():
        return cls, z
    fx = (box[2] - box[0]) / FEAT_N
    fy = (box[3] - box[1]) / FEAT_N
    a = np.minimum(np.maximum(((xy[:, 0] - box[0]) / fx).astype(np.int64), 0), FEAT_N - 1)
    b = np.minimum(np.maximum(((xy[:, 1] - box[1]) / fy).astype(np.int64), 0), FEAT_N - 1)
    empty_here = known & ~occ[a, b]
    if empty_here.any():
        # nearest occupied feature cell of the same 8x8 block (the block is known: it has one)
        e = np.flatnonzero(empty_here)
        bi = (a[e] // BLOCK) * BLOCK
        bj = (b[e] // BLOCK) * BLOCK
        ga = bi[:, None] + _SUB_A[None, :]                    # [E, 64] feature cells of the block
        gb = bj[:, None] + _SUB_B[None, :]
        da = (ga - a[e, None]) * fx
        db = (gb - b[e, None]) * fy
        d2 = np.where(occ[ga, gb], da * da + db * db, np.inf)
        k = d2.argmin(axis=1)
        rows = np.arange(e.size)
        a = a.copy()
        b = b.copy()
        a[e] = ga[rows, k]
        b[e] = gb[rows, k]
    h = height[a, b].astype(np.float64)
    cls[known] = np.where(h[known] < h_th, DYNAMIC, STATIC)
    z[known] = np.maximum(np.minimum(h[known], z_ant), 0.1)
    return cls, z


def segment_blocked(feature_maps, box, a, b, clear_a_m: float = 3.0, clear_b_m: float = 3.0) -> bool:
    """Is the segment a -> b blocked by the LiDAR? An occupied feature cell on it (farther than
    ``clear_a_m`` / ``clear_b_m`` from the ends) whose max height reaches the segment's height there."""
    dens, height = feature_maps[0], feature_maps[1]
    fx = (box[2] - box[0]) / FEAT_N
    fy = (box[3] - box[1]) / FEAT_N
    d = b - a
    L = float(np.hypot(d[0], d[1]))
    if L <= clear_a_m + clear_b_m:
        return False
    n = int(np.ceil(L / (0.5 * min(fx, fy)))) + 1
    if _kernels.AVAILABLE:
        return _kernels.segment_hits(dens, height, box, fx, fy, a, d, clear_a_m / L, 1.0 - clear_b_m / L, n)
    s = np.linspace(clear_a_m / L, 1.0 - clear_b_m / L, n)
    pts = a[None, :] + s[:, None] * d[None, :]
    ia = np.floor((pts[:, 0] - box[0]) / fx).astype(np.int64)
    ib = np.floor((pts[:, 1] - box[1]) / fy).astype(np.int64)
    ok = (ia >= 0) & (ia < FEAT_N) & (ib >= 0) & (ib < FEAT_N)
    ia, ib, z = ia[ok], ib[ok], pts[ok, 2]
    return bool(np.any((dens[ia, ib] > 0) & (height[ia, ib] >= z)))


def los_blocked(feature_maps, box, tx, rx, clear_m: float = 3.0) -> bool:
    """LoS blockage from LiDAR: an occupied feature cell on the Tx-Rx segment (farther than
    ``clear_m`` from both ends, which are the vehicles carrying the antennas) whose max height
    reaches the segment's height there. Cars lower than the antennas do not block."""
    return segment_blocked(feature_maps, box, tx, rx, clear_m, clear_m)


def ground_blocked(feature_maps, box, tx, rx, g, clear_m: float = 3.0) -> bool:
    """Ground reflection blocked: either leg, Tx -> G or G -> Rx, crosses an obstacle the LiDAR sees
    (issue 11: the ground path was never tested, and took all the power of a blocked link). Near
    the reflection point the legs run close to the ground, so nothing is cleared there."""
    return (segment_blocked(feature_maps, box, tx, g, clear_m, 0.0)
            or segment_blocked(feature_maps, box, g, rx, 0.0, clear_m))


def fallback_scatterers(feature_maps, box, tx, rx, h_th, z_ant, dynamic: bool, n: int = 4,
                        clear_m: float = 3.0):
    """Up to ``n`` scatterers of one class on surfaces the LiDAR saw, for a class the recognised map
    left empty while its fitted power share is positive (issue 11: that power went to the ground).

    Candidates: occupied feature cells of the class (max height >= h_th static, < h_th dynamic)
    farther than ``clear_m`` from both antennas (their own vehicles); the ``n`` with the smallest
    excess path length |Tx-s| + |s-Rx| - |Tx-Rx| (the likeliest first-order reflectors).
    Returns (positions [k,3], flat feature-cell ids [k]); the ids keep the draws stable in time."""
    dens, height = feature_maps[0], feature_maps[1]
    fx = (box[2] - box[0]) / FEAT_N
    fy = (box[3] - box[1]) / FEAT_N
    cid = _fallback_cells(dens, height, box, fx, fy, tx, rx, h_th, dynamic, n, clear_m)
    ia, ib = cid // FEAT_N, cid % FEAT_N
    xy = np.stack([box[0] + (ia + 0.5) * fx, box[1] + (ib + 0.5) * fy], 1)
    z = np.maximum(np.minimum(height[ia, ib].astype(np.float64), z_ant), 0.1)
    return np.column_stack([xy, z]).reshape(-1, 3), cid


def _fallback_cells(dens, height, box, fx, fy, tx, rx, h_th, dynamic, n, clear_m) -> np.ndarray:
    """Flat ids (int64) of the chosen fallback cells, in order: compiled where ready, else numpy."""
    if _kernels.AVAILABLE:
        return _kernels.fallback_candidates(dens, height, box, fx, fy, tx, rx, h_th, dynamic, clear_m, n)
    occ = dens > 0
    cls = (height < h_th) if dynamic else (height >= h_th)
    ia, ib = np.nonzero(occ & cls)
    xc, yc = box[0] + (ia + 0.5) * fx, box[1] + (ib + 0.5) * fy
    dt = np.hypot(xc - tx[0], yc - tx[1])
    dr = np.hypot(xc - rx[0], yc - rx[1])
    keep = (dt > clear_m) & (dr > clear_m)
    ia, ib, dt, dr = ia[keep], ib[keep], dt[keep], dr[keep]
    order = np.lexsort((ia * FEAT_N + ib, dt + dr))[:n]
    return (ia[order] * FEAT_N + ib[order]).astype(np.int64)
