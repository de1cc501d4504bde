"""Ground-truth scatterers of a link from its ray-traced paths.

The scatterers are the interaction points of the link's strongest paths: paths within
``dynamic_range_db`` (40 dB) of the strongest one, at most ``max_paths`` (64) of them, and
every interaction of those paths except hits on the ground plane (the ground reflection is
its own channel component in the model). Why these numbers: 40 dB is the range a 2 GHz
channel sounder resolves above its noise floor; in the crossroad the 64 strongest paths carry
>= 99 % of the received power on LoS links (measured with `somv2v dataset info`), and the cap
keeps NLoS links, where diffuse power is spread over hundreds of weak paths, from turning
into a smear of tiny contributions that carry no structure.
"""

from __future__ import annotations

import numpy as np

from somv2v.world.raytrace import LinkPaths


def strongest_paths(paths: LinkPaths, max_paths: int = 64, dynamic_range_db: float = 40.0) -> np.ndarray:
    """Indices of the strongest paths (power-descending) within the dynamic range."""
    p = paths.power
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-p, kind="stable")
    keep = p[order] >= p[order[0]] * 10 ** (-dynamic_range_db / 10)
    return order[keep][:max_paths]


def scatterers_from_paths(paths: LinkPaths, ground_index: int = 0, max_paths: int = 64,
                          dynamic_range_db: float = 40.0, return_objects: bool = False):
    """Interaction points [S, 3] of the strongest paths, without ground-plane hits.

    With ``return_objects``, also the object index [S] each point lies on.
    """
    idx = strongest_paths(paths, max_paths, dynamic_range_db)
    kind, obj, vert = paths.kind[idx], paths.obj[idx], paths.vertices[idx]
    sel = (kind > 0) & (obj != ground_index) & (obj >= 0)
    pts = vert[sel].reshape(-1, 3).astype(np.float32)
    return (pts, obj[sel].astype(np.int32)) if return_objects else pts
