"""Extra ScaR feature layers (issue 10, item 2): the paper's 3 unchanged, live == offline, metadata."""

import hashlib

import numpy as np
import pytest

from somv2v.errors import SomError
from somv2v.scar.features import (FEATURE_LAYERS, POINT_LAYERS, extract_features, extra_layers, mirror_residual,
                                  n_channels, stack_layers)

TX, RX = np.array([0.0, 0.0, 1.75]), np.array([40.0, 0.0, 1.75])
ALL = tuple(FEATURE_LAYERS)
NO_POINTS = tuple(x for x in ALL if x not in POINT_LAYERS)


def _clouds(seed=0, n=5000):
    rng = np.random.default_rng(seed)
    c = np.column_stack([rng.uniform(-40, 80, n), rng.uniform(-40, 40, n), rng.uniform(-0.5, 12, n)])
    return c, c[::2] + 1.0


def test_the_paper_layers_are_bit_identical_to_before():
    # sha256 of extract_features' maps and box on this input, recorded with the code of commit 8436094
    # (before the extra layers existed)
    a, b = _clouds()
    f = extract_features(a, b, TX, RX)
    assert f.maps.shape == (3, 80, 80)
    assert hashlib.sha256(f.maps.tobytes()).hexdigest() == OLD_MAPS_SHA256
    assert hashlib.sha256(f.box.tobytes()).hexdigest() == OLD_BOX_SHA256
    g = extract_features(a, b, TX, RX, layers=ALL)
    assert g.maps.shape == (n_channels(ALL), 80, 80) == (20, 80, 80)   # the paper's 3 + 17 channels of the 16 layers (cell_size has 2)
    assert np.array_equal(g.maps[:3], f.maps)


OLD_MAPS_SHA256 = "ce1c2460551841dd7faf860784b9645d6f221e86cc75b149ee12449ffc673062"
OLD_BOX_SHA256 = "eee15287538967553bc9fcb09dd19adaf45b53de7d7e92301a7ea0869966a21a"


def test_layers_mean_what_they_say():
    a, b = _clouds(1)
    f = extract_features(a, b, TX, RX, layers=NO_POINTS)
    box = f.box
    ant, exc, occ, cw, ch = f.maps[3:]
    # the antenna marks peak at the Tx and Rx cells
    g = 80
    for p in (TX, RX):
        i = int((p[0] - box[0]) / (box[2] - box[0]) * g)
        j = int((p[1] - box[1]) / (box[3] - box[1]) * g)
        assert ant[i, j] == ant.max() or ant[i, j] > 0.6
    # excess path length: >= 0, smallest on the Tx-Rx segment, and no fill in empty cells
    assert exc.min() >= -1e-4 and exc.min() < 1.0
    assert len(np.unique(exc[f.maps[0] == 0])) > 100
    assert np.array_equal(occ > 0, f.maps[0] > 0)
    assert np.allclose(cw, (box[2] - box[0]) / g) and np.allclose(ch, (box[3] - box[1]) / g)


def test_mirror_residual_is_zero_on_a_wall_seen_as_a_mirror():
    # a wall along y = 10 between Tx (0, 0) and Rx (40, 0): its specular point is at x = 20
    xs = np.linspace(0, 40, 4001)
    wall = np.column_stack([xs, np.full_like(xs, 10.0), np.full_like(xs, 2.0)])
    box = np.array([0.0, -10.0, 40.0, 10.0])
    res = mirror_residual(wall, box, TX, RX, 80)
    j = 79  # the wall's row of cells
    i_spec = int(20.0 / 40.0 * 80)
    assert res[i_spec, j] < 0.05  # normal (0, 1) == bisector at the specular point
    assert res[5, j] > res[i_spec, j] + 0.3  # far from it the bisector tilts
    assert np.all(res[:, :70] == 1.0)  # no points: the maximum


def test_live_and_offline_layers_are_equal():
    """The live node computes from fresh clouds; training/evaluation from the stored shard
    (float16 maps, float32 box and antennas). The extra layers must not differ by one bit."""
    a, b = _clouds(2)
    live = extract_features(a, b, TX + 0.123456789, RX - 0.987654321, layers=NO_POINTS)
    stored = live.maps[:3].astype(np.float16)
    off = stack_layers(stored[None], live.box.astype(np.float32)[None], (TX + 0.123456789).astype(np.float32)[None],
                       (RX - 0.987654321).astype(np.float32)[None], NO_POINTS)[0]
    assert np.array_equal(off[3:], live.maps[3:])
    # the mirror layer from the same points
    m_live = extract_features(a, b, TX, RX, layers=("mirror",))
    m_off = extra_layers(m_live.maps[0].astype(np.float16), m_live.box.astype(np.float32), TX, RX, ("mirror",),
                         m_live.valid_points)
    assert np.array_equal(m_off[0], m_live.maps[3])


def test_point_layers_without_points_and_unknown_layers_are_refused():
    with pytest.raises(SomError, match="need the LiDAR points"):
        stack_layers(np.zeros((1, 3, 80, 80)), np.array([[0, 0, 1, 1.0]]), TX[None], RX[None], ("mirror",))
    with pytest.raises(SomError, match="unknown feature layers"):
        n_channels(("antennas", "sonar"))
    with pytest.raises(SomError, match="at most once"):
        n_channels(("excess", "excess"))


def test_a_box_override_keeps_only_its_points():
    a, b = _clouds(3)
    f = extract_features(a, b, TX, RX)
    big = f.box + np.array([-5.0, -5.0, 5.0, 5.0])
    g = extract_features(a, b, TX, RX, box=big)
    assert np.array_equal(g.box, big) and g.n_valid == f.n_valid
    small = np.array([0.0, -5.0, 20.0, 5.0])
    h = extract_features(a, b, TX, RX, box=small)
    vp = h.valid_points
    assert h.n_valid < f.n_valid and vp[:, 0].min() >= 0 and vp[:, 0].max() <= 20
    assert h.maps[0].sum() * h.cell_area == pytest.approx(h.n_valid, rel=1e-5)


class LayeredModel:
    """Stands in for a ScarModel whose metadata names extra layers."""
    layers = ("antennas", "excess", "occupancy", "cell_size", "mirror")

    def __init__(self):
        self.maps = []

    def predict(self, maps, boxes):
        self.maps.append(maps)
        return np.zeros((len(maps), 10, 10), np.float32)


def test_the_scar_node_computes_the_layers_its_model_names():
    from nodes.scar import FramePipeline, fake_scans
    links = [("Car1-Car2", "Car1", "Car2"), ("Car2-Car1", "Car2", "Car1"), ("Car1-Car3", "Car1", "Car3")]
    scans = fake_scans(["Car1", "Car2", "Car3"], seed=4)
    model = LayeredModel()
    pipe = FramePipeline(links, model)
    out = pipe.run(scans, 1)
    assert model.maps[0].shape == (2, 9, 80, 80)  # two unordered pairs: the reverse twin is reused
    world = {v: pipe.world_points(s) for v, s in scans.items()}
    want = extract_features(world["Car1"].points, world["Car3"].points, scans["Car1"].pose[:3], scans["Car3"].pose[:3],
                            layers=LayeredModel.layers)
    assert np.array_equal(model.maps[0][1], want.maps)
    assert out[2].features.shape == (3, 80, 80) and np.array_equal(out[2].features, want.maps[:3])


def test_every_layer_has_an_input_scale_per_channel():
    # a layer without one trained for minutes, then failed when the network was built
    from somv2v.scar.segnet import LAYER_SCALE
    assert set(LAYER_SCALE) == set(FEATURE_LAYERS)
    for name, k in FEATURE_LAYERS.items():
        assert len(LAYER_SCALE[name]) == k, name
