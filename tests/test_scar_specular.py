"""The specular / specular2 feature layers (somv2v/scar/specular.py, issue 10).

A corner of two walls has one first-order reflection point on each wall and one second-order
path (image method); the layers must peak there, be reciprocal in Tx/Rx, follow the world when
it is mirrored, give the same numbers compiled and as Python, and reach the live scar node's
features exactly as the training inputs get them.
"""
import numpy as np
import pytest

from somv2v.scar import specular
from somv2v.scar.features import FeatureConfig, VehicleCloud, extract_features, link_features
from somv2v.scar.grid_skip import chessboard_distance

G = 80
BOX = np.array([-1.0, -1.0, 41.0, 41.0])
TX = np.array([10.0, 20.0, 1.5])
RX = np.array([30.0, 12.0, 1.5])


def corner(seed=0, n=600):
    """Two facades: x = 0 (along y) and y = 0 (along x), 0.5 to 5 m high."""
    rng = np.random.default_rng(seed)
    w1 = np.c_[rng.normal(0, 0.02, n), rng.uniform(0, 40, n), rng.uniform(0.5, 5, n)]
    w2 = np.c_[rng.uniform(0, 40, n), rng.normal(0, 0.02, n), rng.uniform(0.5, 5, n)]
    return np.r_[w1, w2]


def cell_xy(a, b, box=BOX):
    return box[0] + (a + 0.5) * (box[2] - box[0]) / G, box[1] + (b + 0.5) * (box[3] - box[1]) / G


def peak_on_wall(layer, wall):
    """(x, y) of the score-weighted centre of the layer's cells on one wall."""
    a, b = np.nonzero(layer > 0.5)
    xy = np.array([cell_xy(i, j) for i, j in zip(a, b)])
    w = layer[a, b]
    on = np.abs(xy[:, 0]) < 1.0 if wall == "x=0" else np.abs(xy[:, 1]) < 1.0
    assert on.any(), f"no specular cell on wall {wall}"
    return (xy[on] * w[on, None]).sum(0) / w[on].sum()


@pytest.fixture(params=["python", "compiled"])
def mode(request, monkeypatch):
    """The march as Python (what runs without numba, or while a node compiles) and compiled."""
    compiled = specular.warm_up()
    if request.param == "compiled" and not compiled:
        pytest.skip("numba not installed")
    if request.param == "python":
        monkeypatch.setattr(specular, "_second_order", getattr(specular._second_order, "py_func", specular._second_order))
    return request.param


def test_corner_first_and_second_order_vertices(mode):
    L = specular.specular_layers(corner(), BOX, TX, RX, G, ("specular", "specular2"))
    # first order: Tx's image in x = 0 is (-10, 20): its line to Rx crosses x = 0 at y = 18;
    # the image in y = 0 is (10, -20): it crosses y = 0 at x = 22.5
    assert np.allclose(peak_on_wall(L["specular"], "x=0"), [0, 18], atol=2.5)
    assert np.allclose(peak_on_wall(L["specular"], "y=0"), [22.5, 0], atol=2.5)
    # second order: the double image (-10, -20) to Rx crosses y = 0 at x = 15 (p2), and p2 to the
    # single image (-10, 20) crosses x = 0 at y = 12 (p1); the other wall order has no solution
    assert np.allclose(peak_on_wall(L["specular2"], "x=0"), [0, 12], atol=2.5)
    assert np.allclose(peak_on_wall(L["specular2"], "y=0"), [15, 0], atol=2.5)
    # far from every vertex the walls score nothing, and empty cells are 0
    far_a, far_b = int((0 + 1) / 42 * G), int((38 + 1) / 42 * G)
    assert L["specular"][far_a, far_b] < 0.05 and L["specular2"][far_a, far_b] < 0.05
    assert L["specular"][40, 40] == 0 and L["specular2"][40, 40] == 0


def test_reciprocal_in_tx_rx(mode):
    pts = corner(1)
    a = specular.specular_layers(pts, BOX, TX, RX, G, ("specular", "specular2"))
    b = specular.specular_layers(pts, BOX, RX, TX, G, ("specular", "specular2"))
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=1e-12, err_msg=k)


def test_mirrored_world_mirrors_the_layers(mode):
    """x -> 40 - x maps the box onto itself (cells flip along x) and a facade onto a facade."""
    pts = corner(2)
    box = np.array([0.0, -1.0, 40.0, 41.0])
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] < 40)]
    flip = lambda p: np.c_[40.0 - p[..., 0], p[..., 1:]] if p.ndim == 2 else np.r_[40.0 - p[0], p[1:]]  # noqa: E731
    a = specular.specular_layers(pts, box, TX, RX, G, ("specular", "specular2"))
    b = specular.specular_layers(flip(pts), box, flip(TX), flip(RX), G, ("specular", "specular2"))
    for k in a:
        diff = np.abs(a[k] - b[k][::-1])
        # a ray that grazes a cell corner may fall on either side after the flip: a few cells only
        assert np.mean(diff > 1e-6) < 0.01, k
        assert np.abs(a[k].sum() - b[k].sum()) < 0.02 * a[k].sum(), k


def test_compiled_equals_python():
    if not specular.warm_up():
        pytest.skip("numba not installed")
    compiled = specular._second_order
    py = getattr(compiled, "py_func", compiled)
    n, mx, my, th = specular.surface_stats(corner(3), BOX, G)
    f = lambda a: np.ascontiguousarray(np.nan_to_num(a).reshape(G, G))  # noqa: E731
    outs = []
    for k in (compiled, py):
        out = np.ones((G, G))
        k(f(n), f(mx), f(my), f(th), BOX, TX[0], TX[1], RX[0], RX[1], 2, 3.0, out,
          chessboard_distance(f(n) >= specular.MIN_POINTS))
        outs.append(out)
    assert (outs[0] < 1).sum() > 50
    np.testing.assert_array_equal(outs[0], outs[1])


def test_chessboard_distance_is_the_brute_force_distance():
    """grid_skip's two chamfer passes against the distance to every solid cell, on random grids of
    several densities and shapes, compiled and as Python; a grid without solid cells is g0 + g1 away."""
    compiled = specular._chessboard if specular.warm_up() else None
    rng = np.random.default_rng(0)
    for shape, p in (((17, 23), 0.02), ((30, 30), 0.1), ((9, 40), 0.3), ((12, 12), 0.0)):
        solid = rng.random(shape) < p
        a, b = np.nonzero(solid)
        i, j = np.indices(shape)
        want = (np.full(shape, sum(shape)) if not len(a) else
                np.max(np.abs(np.stack([i[..., None] - a, j[..., None] - b])), axis=0).min(-1))
        np.testing.assert_array_equal(chessboard_distance(solid), want)
        if compiled is not None:
            np.testing.assert_array_equal(compiled(solid), want)


def test_live_features_equal_training_inputs():
    """The scar node's link_features and the offline extract_features give the same layers."""
    cfg = FeatureConfig()
    rng = np.random.default_rng(4)
    pts = corner(4)
    car = np.c_[rng.normal(20, 1, 300), rng.normal(16, 1, 300), rng.uniform(0.3, 1.5, 300)]
    layers = ("specular", "specular2", "antennas")
    live = link_features(VehicleCloud(pts, cfg), VehicleCloud(car, cfg), TX, RX, cfg, layers)
    offline = extract_features(pts, car, TX, RX, cfg, layers)
    assert live.maps.shape == (3 + 3, cfg.grid, cfg.grid)
    np.testing.assert_array_equal(live.maps, offline.maps)
    assert live.maps[3].max() > 0.9 and live.maps[4].max() > 0.5


def test_layers_need_points():
    from somv2v.errors import SomError
    from somv2v.scar.features import extra_layers
    with pytest.raises(SomError, match="need the LiDAR points"):
        extra_layers(np.zeros((G, G)), BOX, TX, RX, ("specular2",), None)


def test_compiled_surface_sums_and_surface_cells_only_equal_the_whole_grid_numpy(monkeypatch):
    """The compiled one-pass sums equal np.bincount's, and the first-order residual computed on the
    surface cells only equals the whole-grid formula, bit for bit."""
    from somv2v.scar.features import _cell_centres
    rng = np.random.default_rng(5)
    pts = np.r_[corner(5), np.c_[rng.uniform(-1, 41, 3000), rng.uniform(-1, 41, 3000), rng.uniform(0, 5, 3000)]]
    pts = np.r_[pts, [[41.0, 41.0, 1.0], [-1.0, 20.0, 1.0]]].astype(np.float32)  # the box's edges
    if not specular.warm_up():
        pytest.skip("numba not installed")
    compiled = specular.surface_stats(pts, BOX, G)
    monkeypatch.setattr(specular, "AVAILABLE", False)
    numpy_path = specular.surface_stats(pts, BOX, G)
    for a, b in zip(compiled, numpy_path):
        np.testing.assert_array_equal(a, b)
    n, _, _, theta = compiled
    assert (n >= 3).sum() > 100
    # the whole-grid formula (as the mirror layer had it)
    gx, gy, _, _ = _cell_centres(BOX, G)
    px, py = gx.ravel(), gy.ravel()
    ut, ur = np.stack([TX[0] - px, TX[1] - py]), np.stack([RX[0] - px, RX[1] - py])
    b = ut / np.maximum(np.hypot(*ut), 1e-9) + ur / np.maximum(np.hypot(*ur), 1e-9)
    b /= np.maximum(np.hypot(*b), 1e-9)
    ref = np.where(n >= 3, np.nan_to_num(np.abs(np.cos(theta) * b[0] + np.sin(theta) * b[1]), nan=1.0), 1.0)
    np.testing.assert_array_equal(specular.first_order_residual(n, theta, BOX, TX, RX, G), ref.reshape(G, G))
