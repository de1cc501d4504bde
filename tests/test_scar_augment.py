"""Point-level augmentation (issue 10, item 4): rotate the world and the label rotates."""

import numpy as np
import pytest

from somv2v.scar.augment import PointAugment, augment_link, transform_world
from somv2v.scar.features import FeatureConfig, extract_features, scatterer_label
from somv2v.scar.metrics import lidar_occupancy

TX, RX = np.array([3.0, -2.0, 1.75]), np.array([38.0, 6.0, 1.75])
LAYERS = ("antennas", "excess", "occupancy")


def _world(seed=0):
    """Two walls and clutter, with scatterers on the walls."""
    rng = np.random.default_rng(seed)
    n = 4000
    w1 = np.column_stack([rng.uniform(-5, 45, n), np.full(n, 14.0) + rng.normal(0, 0.05, n), rng.uniform(0.3, 7, n)])
    w2 = np.column_stack([rng.uniform(-5, 45, n), np.full(n, -12.0) + rng.normal(0, 0.05, n), rng.uniform(0.3, 7, n)])
    clutter = np.column_stack([rng.uniform(-5, 45, 800), rng.uniform(-12, 14, 800), rng.uniform(0.3, 3, 800)])
    sc = np.column_stack([rng.uniform(0, 40, 12), np.where(np.arange(12) % 2, 14.0, -12.0), rng.uniform(1, 3, 12)])
    return np.concatenate([w1, w2, clutter]), sc


def _sample(points, tx, rx, sc, layers=LAYERS):
    f = extract_features(points, np.zeros((0, 3)), tx, rx, layers=layers)
    return f, scatterer_label(sc, f.box, tx, rx)[0]


def test_a_quarter_turn_of_the_world_turns_maps_and_label():
    pts, sc = _world()
    f0, l0 = _sample(pts, TX, RX, sc)
    assert l0.sum() > 0
    p, t, r, s = transform_world(pts, TX, RX, sc, np.pi / 2)
    f1, l1 = _sample(p, t, r, s)
    # (x, y) -> (-y, x): new cell (a, b) is old cell (b, g-1-a), numpy's rot90
    np.testing.assert_allclose(f1.maps, np.rot90(f0.maps, 1, axes=(1, 2)), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(l1, np.rot90(l0), rtol=1e-5)


@pytest.mark.parametrize("deg", [37.0, -121.0, 200.0])
def test_any_yaw_keeps_the_label_on_the_lidar_surfaces(deg):
    pts, sc = _world(1)
    _, l0 = _sample(pts, TX, RX, sc)
    p, t, r, s = transform_world(pts, TX, RX, sc, np.radians(deg), shift=(7.0, -3.0))
    f, lab = _sample(p, t, r, s)
    occ = lidar_occupancy(f.maps[None])[0]
    # every counted scatterer sits on a wall: its label cell must hold LiDAR points after the turn too
    assert lab.sum() > 0 and np.all(occ[lab > 0])
    # turning back (rotate about the moved midpoint, shift back) gives the original sample
    back = transform_world(p, t, r, s, -np.radians(deg), shift=(-7.0, 3.0))
    np.testing.assert_allclose(back[1], TX, atol=1e-9)
    f2, l2 = _sample(*back)
    f0, _ = _sample(pts, TX, RX, sc)
    np.testing.assert_allclose(l2, l0, rtol=1e-5)
    np.testing.assert_allclose(f2.maps, f0.maps, rtol=1e-4, atol=1e-3)


def test_translation_changes_nothing():
    pts, sc = _world(2)
    f0, l0 = _sample(pts, TX, RX, sc)
    f1, l1 = _sample(*transform_world(pts, TX, RX, sc, 0.0, shift=(123.4, -56.7)))
    np.testing.assert_allclose(f1.maps, f0.maps, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(l1, l0, rtol=1e-5)


def test_augment_link_jitter_dropout_noise_keep_maps_and_label_consistent():
    pts, sc = _world(3)
    rng = np.random.default_rng(0)
    aug = PointAugment(prob=1.0, yaw_deg=180, translate_m=20, box_jitter=0.2, dropout=0.5, noise_m=0.03)
    f0, _ = _sample(pts, TX, RX, sc)
    for _ in range(5):
        maps, lab, box = augment_link(pts, TX, RX, sc, rng, aug, FeatureConfig(), LAYERS)
        assert maps.shape == (6, 80, 80) and lab.shape == (10, 10)
        cell = (box[2] - box[0]) * (box[3] - box[1]) / 80**2
        n_pts = maps[0].sum() * cell
        assert 0 < n_pts < f0.n_valid  # dropout thinned the cloud
        assert np.array_equal(maps[5] > 0, maps[0] > 0)  # the occupancy layer follows the new cloud
        assert np.all(lidar_occupancy(maps[None])[0][lab > 0])  # the label stays on the LiDAR surfaces
