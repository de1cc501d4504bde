"""Ground-truth scatterers of a link from its ray-traced paths.

The scatterers are the interaction points of the link's strongest *specular* paths: paths
whose every interaction is a specular reflection (LoS excluded: it has none), within
``dynamic_range_db`` (40 dB) of the strongest path of any kind, at most ``max_paths`` (64)
of them, and every interaction of those paths except hits on the ground plane (the ground
reflection is its own channel component in the model).

Why specular only (``which="specular"``, the default since the relabel of 2026-12-13):
a label must be a property of the scene, not of the ray tracer's Monte Carlo sampling.
Sionna RT turns every sampled ray that hits a surface into its own diffuse path, whose power
shrinks with the number of rays; selecting the "strongest diffuse paths" therefore selects
different points when the ray count or the seed changes. Measured on 8 high-VTD snapshots
x 18 links (``benchmarks/label_stability.py``): between two RT runs of the same scene,
the old all-kinds label agrees with itself to P_reg 0.69 (seed 7 vs 8, 50k rays) and 0.27
(50k vs 200k rays); the specular label to 0.98 in both. Specular paths are exact geometric
solutions (image method), like the reflection paths a Wireless InSite run (the paper's tool,
diffuse scattering off by default) reports. Diffuse power is not lost: it stays in the stored
paths and in the channel model's fitted power shares.

``which="all"`` keeps the previous definition (any kind) for comparison. 40 dB is the range
a 2 GHz channel sounder resolves above its noise floor.
"""

from __future__ import annotations

import numpy as np

from somv2v.world.raytrace import LinkPaths

SCATTERER_PATHS = ("specular", "all", "specular+diffuse")
SPECULAR = 1  # sionna.rt.constants.InteractionType.SPECULAR
DIFFUSE = 2  # sionna.rt.constants.InteractionType.DIFFUSE
DIFFUSE_PATCH_M = 1.0  # edge of the surface patches that diffuse power is summed over


def is_specular(kind: np.ndarray) -> np.ndarray:
    """Paths [P, D] whose interactions are all specular reflections (and at least one)."""
    kind = np.asarray(kind)
    return ((kind == 0) | (kind == SPECULAR)).all(1) & (kind > 0).any(1)


def strongest_paths(paths: LinkPaths, max_paths: int = 64, dynamic_range_db: float = 40.0,
                    which: str = "specular") -> np.ndarray:
    """Indices of the strongest paths (power-descending) within the dynamic range.

    The range is counted from the strongest path of any kind (usually the LoS); ``which``
    then keeps only specular paths, or all of them.
    """
    if which not in SCATTERER_PATHS:
        raise ValueError(f"scatterer paths {which!r}: expected one of {SCATTERER_PATHS}")
    if which == "specular+diffuse":
        which = "specular"  # the diffuse part is aggregated by diffuse_patches, not picked per path
    p = paths.power
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-p, kind="stable")
    keep = p[order] >= p[order[0]] * 10 ** (-dynamic_range_db / 10)
    if which == "specular":
        keep &= is_specular(paths.kind[order])
    return order[keep][:max_paths]


def scatterer_hits(kind: np.ndarray, obj: np.ndarray, ground_index: int = 0) -> np.ndarray:
    """Interactions [..., D] that count as scatterers: real ones, on an object, not on the ground plane."""
    return (kind > 0) & (obj != ground_index) & (obj >= 0)


def scatterers_from_paths(paths: LinkPaths, ground_index: int = 0, max_paths: int = 64,
                          dynamic_range_db: float = 40.0, return_objects: bool = False,
                          which: str = "specular"):
    """Interaction points [S, 3] of the strongest paths, without ground-plane hits.

    With ``return_objects``, also the object index [S] each point lies on.
    """
    idx = strongest_paths(paths, max_paths, dynamic_range_db, which)
    kind, obj, vert = paths.kind[idx], paths.obj[idx], paths.vertices[idx]
    sel = scatterer_hits(kind, obj, ground_index)
    pts = vert[sel].reshape(-1, 3).astype(np.float32)
    ob = obj[sel].astype(np.int32)
    if which == "specular+diffuse":
        dp, dob, _ = diffuse_patches(paths, ground_index, dynamic_range_db)
        pts, ob = np.concatenate([pts, dp]), np.concatenate([ob, dob])
    return (pts, ob) if return_objects else pts


def diffuse_patches(paths: LinkPaths, ground_index: int = 0, dynamic_range_db: float = 40.0,
                    patch_m: float = DIFFUSE_PATCH_M):
    """Diffuse scattering as scatterers that converge with the ray count.

    Sionna RT makes every sampled ray that hits a surface into its own diffuse path, with a
    power of ~1/rays: one such path is a sample, not a scatterer. Their *sum* over a surface
    patch is a Monte Carlo estimate of the power that patch scatters toward the Rx, and that
    converges as rays grow. So the diffuse power of each path is summed per (object, patch)
    at its diffuse interaction points (``patch_m`` cubes, world-aligned; ground hits left
    out, as the ground is its own channel component), and a patch whose summed power is
    within ``dynamic_range_db`` of the strongest path of any kind becomes one scatterer at
    its power-weighted centroid (which lies on the surface).

    Returns (points float32 [S, 3], objects int32 [S], mask [P] of the diffuse paths whose
    power a kept patch carries: for the completeness figure).
    """
    p = paths.power
    kind, obj, vert = np.asarray(paths.kind), np.asarray(paths.obj), np.asarray(paths.vertices)
    empty = (np.zeros((0, 3), np.float32), np.zeros(0, np.int32), np.zeros(len(p), bool))
    if len(p) == 0:
        return empty
    hit = (kind == DIFFUSE) & (obj != ground_index) & (obj >= 0)  # [P, D]
    pi, di = np.nonzero(hit)
    if len(pi) == 0:
        return empty
    pts = vert[pi, di].astype(np.float64)
    w = p[pi]
    cell = np.floor(pts / patch_m).astype(np.int64)
    key = np.column_stack([obj[pi, di].astype(np.int64), cell])
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    tot = np.bincount(inv, weights=w, minlength=len(uniq))
    keep = tot >= p.max() * 10 ** (-dynamic_range_db / 10)
    if not keep.any():
        return empty
    cen = np.stack([np.bincount(inv, weights=w * pts[:, k], minlength=len(uniq)) for k in range(3)], 1)
    cen = cen[keep] / tot[keep, None]
    carried = np.zeros(len(p), bool)
    carried[pi[keep[inv]]] = True
    return cen.astype(np.float32), uniq[keep, 0].astype(np.int32), carried


def label_power_share(paths: LinkPaths, ground_index: int = 0, max_paths: int = 64,
                      dynamic_range_db: float = 40.0, which: str = "specular") -> dict:
    """How much of the link's non-LoS ray-traced power a label definition accounts for.

    ``label``: share carried by the label's paths (specular paths picked, diffuse paths whose
    patch was kept); ``with_ground``: the same plus the specular ground reflection, which
    the channel model has as its own component.
    """
    p = paths.power
    kind, obj = np.asarray(paths.kind), np.asarray(paths.obj)
    has = kind > 0
    nlos = has.any(1)
    total = float(p[nlos].sum())
    if total <= 0:
        return {"label": float("nan"), "with_ground": float("nan"), "nlos_power": 0.0}
    mask = np.zeros(len(p), bool)
    mask[strongest_paths(paths, max_paths, dynamic_range_db, which)] = True
    if which == "specular+diffuse":
        mask |= diffuse_patches(paths, ground_index, dynamic_range_db)[2]
    ground_only = is_specular(kind) & ((obj == ground_index) | ~has).all(1)
    mask &= nlos
    return {"label": float(p[mask & ~ground_only].sum() / total),
            "with_ground": float(p[mask | ground_only].sum() / total), "nlos_power": total}
