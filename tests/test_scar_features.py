"""ScaR preprocessing and features: filters, VR, grid maps and the label."""

import numpy as np
import pytest

from somv2v.scar.features import (FeatureConfig, extract_features, in_vr, scatterer_label,
                                  valid_points, vr_major_axis)

TX, RX = np.array([0.0, 0.0, 1.75]), np.array([40.0, 0.0, 1.75])


def _cloud(n=5000, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-40, 80, n), rng.uniform(-40, 40, n), rng.uniform(-0.5, 12, n)])


def test_ground_height_and_vr_filters():
    cfg = FeatureConfig()
    pts = valid_points(_cloud(), _cloud(seed=1), TX, RX, cfg)
    assert pts[:, 2].min() >= cfg.h_ground_m and pts[:, 2].max() <= cfg.h_max_m
    s = np.linalg.norm(pts - TX, axis=1) + np.linalg.norm(pts - RX, axis=1)
    assert s.max() <= vr_major_axis(40.0, cfg) + 1e-9
    # and nothing inside the VR was dropped
    allp = np.concatenate([_cloud(), _cloud(seed=1)])
    ok = (allp[:, 2] >= cfg.h_ground_m) & (allp[:, 2] <= cfg.h_max_m) & in_vr(allp, TX, RX, cfg)
    assert ok.sum() == len(pts)


def test_vr_rule_needs_no_rt():
    cfg = FeatureConfig(vr_min_margin_m=10)
    assert vr_major_axis(100.0, cfg) == pytest.approx(np.sqrt(2) * 100)  # 2b = 2c = D
    assert vr_major_axis(5.0, cfg) == pytest.approx(25.0)  # short link: margin rule
    # A point on the ellipse's minor axis end is inside, one just past it is not.
    a = vr_major_axis(40.0, cfg) / 2
    b = np.sqrt(a**2 - 20.0**2)
    assert in_vr(np.array([[20.0, b - 0.01, 1.75]]), TX, RX, cfg)[0]
    assert not in_vr(np.array([[20.0, b + 0.01, 1.75]]), TX, RX, cfg)[0]


def test_density_integrates_to_the_number_of_valid_points():
    f = extract_features(_cloud(), _cloud(seed=2), TX, RX)
    assert f.maps.shape == (3, 80, 80) and f.maps.dtype == np.float32
    assert f.maps[0].sum() * f.cell_area == pytest.approx(f.n_valid, rel=1e-5)
    # the box is the bounding box of the valid points
    vp = f.valid_points
    assert np.allclose(f.box, [vp[:, 0].min(), vp[:, 1].min(), vp[:, 0].max(), vp[:, 1].max()], atol=1e-4)


def test_height_and_position_encoding():
    pts = np.array([[10.0, 0.0, 1.0], [10.01, 0.01, 3.0], [30.0, 5.0, 2.0], [35.0, -5.0, 4.0]])
    f = extract_features(pts, np.zeros((0, 3)), TX, RX, FeatureConfig(vr_min_margin_m=20))
    occ = f.maps[0] > 0
    assert occ.sum() == 3  # the first two points share a cell
    from somv2v.scar.features import cell_index
    ix, iy, _ = cell_index(pts[:, :2], f.box, 80)
    assert f.maps[1][ix[0], iy[0]] == pytest.approx(3.0)  # max height of the shared cell
    assert f.maps[1][ix[3], iy[3]] == pytest.approx(4.0)
    # position encoding: mean horizontal distance of the cell centre to Tx and Rx
    cw, ch = (f.box[2] - f.box[0]) / 80, (f.box[3] - f.box[1]) / 80
    c = np.array([f.box[0] + (ix[2] + 0.5) * cw, f.box[1] + (iy[2] + 0.5) * ch])
    want = 0.5 * (np.hypot(*(c - TX[:2])) + np.hypot(*(c - RX[:2])))
    assert f.maps[2][ix[2], iy[2]] == pytest.approx(want, rel=1e-5)
    # empty cells carry the maximum of the occupied cells' distance encoding
    assert np.allclose(f.maps[2][~occ], f.maps[2][occ].max())


def test_label_counts_scatterers_inside_vr_and_box():
    box = np.array([0.0, -10.0, 40.0, 10.0])
    sc = np.array([[1.0, -9.0, 1.0], [1.5, -9.5, 2.0], [39.0, 9.0, 1.0], [200.0, 0.0, 1.0]])
    lab, kept = scatterer_label(sc, box, TX, RX)
    area = 4.0 * 2.0
    assert lab.shape == (10, 10)
    assert lab[0, 0] == pytest.approx(2 / area) and lab[9, 9] == pytest.approx(1 / area)
    assert kept.tolist() == [True, True, True, False]
    assert lab.sum() * area == pytest.approx(3)


def test_empty_cloud_still_gives_a_box():
    f = extract_features(np.zeros((0, 3)), np.zeros((0, 3)), TX, RX)
    assert f.n_valid == 0 and f.box[2] > f.box[0] and np.all(f.maps[0] == 0)


def _link(seed=3):
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-30, 30, 4000), rng.uniform(-20, 25, 4000), rng.uniform(0.3, 7, 4000)])
    sc = np.column_stack([rng.uniform(-25, 25, 40), rng.uniform(-15, 20, 40), rng.uniform(0.5, 3, 40)])
    return pts, sc, np.array([-12.0, 3.0, 1.9]), np.array([14.0, -6.0, 1.9])


@pytest.mark.parametrize("name", ["mirror x", "mirror y", "swap axes"])
def test_mirroring_the_world_mirrors_the_maps_and_label(name):
    """The symmetry the training augmentation (somv2v.scar.train.dihedral_augment) relies on."""
    from somv2v.scar.features import extract_features, scatterer_label
    pts, sc, tx, rx = _link()
    T = {"mirror x": np.diag([-1.0, 1, 1]), "mirror y": np.diag([1.0, -1, 1]),
         "swap axes": np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 1]])}[name]
    f0 = extract_features(pts, pts[:0], tx, rx)
    l0, _ = scatterer_label(sc, f0.box, tx, rx)
    f1 = extract_features(pts @ T.T, pts[:0], T @ tx, T @ rx)
    l1, _ = scatterer_label(sc @ T.T, f1.box, T @ tx, T @ rx)
    op = {"mirror x": lambda a: np.flip(a, -2), "mirror y": lambda a: np.flip(a, -1),
          "swap axes": lambda a: np.swapaxes(a, -2, -1)}[name]
    assert l0.sum() > 0
    np.testing.assert_allclose(f1.maps, op(f0.maps), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(l1, op(l0), rtol=1e-5)


def test_dihedral_augment_moves_maps_and_label_together():
    torch = pytest.importorskip("torch")
    from somv2v.scar.train import dihedral_augment
    rng = np.random.default_rng(0)
    y = torch.from_numpy(rng.random((64, 10, 10)).astype(np.float32))
    x = y.repeat_interleave(8, -2).repeat_interleave(8, -1)[:, None].repeat(1, 3, 1, 1)  # maps = label blown up
    xa, ya = dihedral_augment(x, y, rng)
    assert torch.equal(xa[:, 0, ::8, ::8], ya)  # same transform on both, sample by sample
    assert not torch.equal(ya, y) and torch.equal(x[:, 0, ::8, ::8], y)  # changed, input untouched
    changed = (ya != y).flatten(1).any(1).float().mean()
    assert 0.7 < changed < 0.98  # 7 of the 8 group elements change a random map
