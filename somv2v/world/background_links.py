"""Background vehicles as extra link ends of a training scene (issue 10, item 1).

Why: a scene's 18 links put the antennas on the same six vehicles, so a training scene shows
the network six Tx/Rx tracks. The background traffic of the high and medium VTD drives and
parks in the same streets; making some of it transmit and receive adds antenna positions
(parking lanes, the other lanes, other stretches of the street) at no cost in scenes. The ray
tracer then solves those ends too, and each new link gets its features and label exactly as the
scene's own links.

Which vehicles: the ``k`` background vehicles of the VTD whose mean distance to the scene's link
vehicles, over the scene's snapshots, is the smallest. Those links stay within the LiDAR's and
the features' range, as the scene's own links do; a vehicle 130 m down the street would give
links that mostly leave the 120 m LiDAR range. Each chosen vehicle is linked, one direction only,
to every link vehicle and to the chosen vehicles before it: the features and the label are
reciprocal (A->B and B->A are twins), so the reverse direction would add no geometry. Low VTD has
no background vehicles, so it gets no extra links.

Only ``train``-role scenes get them (``dataset_scenario``): the held-out validation and test
scenes keep their own links, so held-out figures stay comparable between datasets built with and
without. The builder, the dataset manifest (``links``) and ``scar.augment.CloudSource`` (which
regenerates the LiDAR for the point layers) all go through ``dataset_scenario``, so they agree on
which links a shard holds.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from somv2v.world.scenario import Link, Scenario

BACKGROUND_STREET = "background"  # the ``street`` of an extra link (manifest ``streets``)


def background_ends(sc: Scenario, vtd: str, k: int) -> list[str]:
    """The ``k`` background vehicles of ``vtd`` closest, on average over the run, to the link vehicles."""
    ends = sc.link_vehicles()
    names = [n for n in sc.vtd[vtd] if n not in ends]
    if k <= 0 or not names:
        return []
    snaps = np.linspace(1, sc.snapshots, min(sc.snapshots, 16)).round().astype(int)
    link_pos = np.array([[sc.vehicles[n].centre(s)[:2] for n in ends] for s in snaps])  # [S, E, 2]
    mean_d = []
    for n in names:
        p = np.array([sc.vehicles[n].centre(s)[:2] for s in snaps])  # [S, 2]
        mean_d.append(float(np.linalg.norm(link_pos - p[:, None, :], axis=-1).mean()))
    order = sorted(range(len(names)), key=lambda i: (mean_d[i], names[i]))  # ties by name: deterministic
    return [names[i] for i in order[:k]]


def with_background_links(sc: Scenario, vtd: str, k: int) -> Scenario:
    """``sc`` with the links of ``k`` background vehicles of ``vtd`` appended after its own."""
    extra = background_ends(sc, vtd, k)
    if not extra:
        return sc
    links = list(sc.links)
    ends = sc.link_vehicles()
    for i, e in enumerate(extra):
        for v in ends + extra[:i]:
            links.append(Link(name=f"{e}-{v}", tx=e, rx=v, street=BACKGROUND_STREET))
    return dataclasses.replace(sc, links=tuple(links))


def dataset_scenario(sc: Scenario, vtd: str, background: int, role: str) -> Scenario:
    """The scenario whose links a dataset's ``vtd`` directory holds: a training scene's own links
    plus ``background`` vehicles' (``BuildConfig.background_ends``); a held-out scene's own."""
    if background > 0 and role == "train":
        return with_background_links(sc, vtd, background)
    return sc
