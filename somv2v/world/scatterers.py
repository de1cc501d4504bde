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

SCATTERER_PATHS = ("specular", "all")
SPECULAR = 1  # sionna.rt.constants.InteractionType.SPECULAR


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
    p = paths.power
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-p, kind="stable")
    keep = p[order] >= p[order[0]] * 10 ** (-dynamic_range_db / 10)
    if which == "specular":
        keep &= is_specular(paths.kind[order])
    return order[keep][:max_paths]


def scatterers_from_paths(paths: LinkPaths, ground_index: int = 0, max_paths: int = 64,
                          dynamic_range_db: float = 40.0, return_objects: bool = False,
                          which: str = "specular"):
    """Interaction points [S, 3] of the strongest paths, without ground-plane hits.

    With ``return_objects``, also the object index [S] each point lies on.
    """
    idx = strongest_paths(paths, max_paths, dynamic_range_db, which)
    kind, obj, vert = paths.kind[idx], paths.obj[idx], paths.vertices[idx]
    sel = (kind > 0) & (obj != ground_index) & (obj >= 0)
    pts = vert[sel].reshape(-1, 3).astype(np.float32)
    return (pts, obj[sel].astype(np.int32)) if return_objects else pts
