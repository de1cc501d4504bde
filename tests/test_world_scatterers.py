"""Which ray-traced paths become label scatterers (somv2v.world.scatterers), on hand-made paths."""

import numpy as np
import pytest

from somv2v.world.raytrace import LinkPaths
from somv2v.world.scatterers import is_specular, scatterers_from_paths, strongest_paths

NONE, SPEC, DIFF = 0, 1, 2


def _paths(kinds, powers_db, objs=None):
    kind = np.array(kinds, np.uint8)
    p = len(kind)
    obj = np.where(kind > 0, 5 if objs is None else np.array(objs), -1).astype(np.int32)
    vert = np.arange(p * 2 * 3, dtype=np.float32).reshape(p, 2, 3)
    gain = (10 ** (np.array(powers_db, float) / 20)).astype(np.complex64)
    return LinkPaths(delay=np.arange(p, dtype=float), gain=gain, doppler=np.zeros(p, np.float32),
                     kind=kind, vertices=vert, obj=obj)


def test_is_specular_needs_every_interaction_specular():
    k = np.array([[NONE, NONE], [SPEC, NONE], [SPEC, SPEC], [SPEC, DIFF], [DIFF, NONE]])
    assert is_specular(k).tolist() == [False, True, True, False, False]


def test_specular_selection_counts_the_range_from_the_strongest_path_of_any_kind():
    # LoS at 0 dB, a diffuse path at -3 dB, specular paths at -10, -39 and -41 dB
    lp = _paths([[NONE, NONE], [DIFF, NONE], [SPEC, NONE], [SPEC, SPEC], [SPEC, NONE]], [0, -3, -10, -39, -41])
    assert strongest_paths(lp, 64, 40.0, "specular").tolist() == [2, 3]
    assert strongest_paths(lp, 64, 40.0, "all").tolist() == [0, 1, 2, 3]
    assert strongest_paths(lp, 1, 40.0, "specular").tolist() == [2]
    with pytest.raises(ValueError, match="scatterer paths"):
        strongest_paths(lp, 64, 40.0, "diffuse")


def test_scatterers_are_the_interaction_points_without_the_ground():
    ground = 0
    lp = _paths([[SPEC, SPEC], [SPEC, NONE], [DIFF, NONE]], [-5, -6, -1], objs=[[ground, 7], [8, -1], [9, -1]])
    pts, obj = scatterers_from_paths(lp, ground_index=ground, return_objects=True)
    assert obj.tolist() == [7, 8]  # the ground hit of path 0 and the diffuse path 2 are not scatterers
    assert np.array_equal(pts, np.stack([lp.vertices[0, 1], lp.vertices[1, 0]]))
    _, obj_all = scatterers_from_paths(lp, ground_index=ground, return_objects=True, which="all")
    assert sorted(obj_all.tolist()) == [7, 8, 9]
