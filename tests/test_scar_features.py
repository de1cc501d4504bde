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
