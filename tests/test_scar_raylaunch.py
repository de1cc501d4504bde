"""The ``sbr`` feature layer: specular paths traced over the LiDAR surfaces (somv2v/scar/raylaunch.py).

A corner of two walls has one first-order reflection point on each wall and one second-order
path (image method): the traced layer must mark those and little else, ignore what lies below
the antennas, stop at what stands in the way, be reciprocal in Tx/Rx, turn with the world, give
the same numbers compiled and as Python, and reach the live scar node exactly as training gets it.
``sbr_image`` (the same launch's cell sequences solved by the image method) must keep those
vertices and drop a near miss that the ``sbr`` layer's reception radius lets through.
``sbr_low`` (a second launch in which the cells under the antennas reflect too) must mark a car
side's reflection, which the first launch passes over, and nothing of a scene without low surfaces.
"""
import numpy as np
import pytest

from somv2v.scar import raylaunch
from somv2v.scar.features import FeatureConfig, VehicleCloud, extract_features, link_features

G = 80
BOX = np.array([-1.0, -1.0, 41.0, 41.0])
TX = np.array([10.0, 20.0, 1.5])
RX = np.array([30.0, 12.0, 1.5])


def wall(x0, y0, x1, y1, n=600, seed=0, top=5.0):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 1, n)
    return np.c_[x0 + t * (x1 - x0) + rng.normal(0, 0.02, n), y0 + t * (y1 - y0) + rng.normal(0, 0.02, n),
                 rng.uniform(0.5, top, n)]


def corner(seed=0):
    """Two facades, x = 0 and y = 0, 0.5 to 5 m high."""
    return np.r_[wall(0, 0, 0, 40, seed=seed), wall(0, 0, 40, 0, seed=seed + 100)]


def score_near(layer, x, y, r=1.5, box=BOX):
    """Highest layer value among cells whose centre lies within r (m) of (x, y)."""
    c = (np.arange(G) + 0.5) * (box[2] - box[0]) / G + box[0]
    gx, gy = np.meshgrid(c, c, indexing="ij")
    return float(layer[np.hypot(gx - x, gy - y) < r].max())


def test_corner_marks_the_image_method_vertices():
    L = raylaunch.sbr_layer(corner(), BOX, TX, RX, G)
    # first order: (0, 18) on x = 0 and (22.5, 0) on y = 0; second order: (0, 12) and (15, 0)
    # (the double image (-10, -20) to Rx crosses y = 0 at x = 15, then x = 0 at y = 12)
    for x, y in ((0, 18), (22.5, 0), (0, 12), (15, 0)):
        assert score_near(L, x, y) > 0.9, (x, y)
    # far along the walls nothing is traced, and cells without points are 0
    assert score_near(L, 0, 36, r=3) == 0 and score_near(L, 36, 0, r=3) == 0
    assert L[40, 40] == 0
    # the marked cells are few: a path, not a wall
    assert (L > 0.5).sum() < 40


def test_low_objects_are_transparent_and_tall_ones_block():
    base = raylaunch.sbr_layer(corner(), BOX, TX, RX, G)
    # a car body (top 1.2 m, under the 1.5 m antennas) across Tx's first-order ray to (0, 18)
    car = wall(4, 16, 4, 21, n=300, seed=7, top=1.2)
    low = raylaunch.sbr_layer(np.r_[corner(), car], BOX, TX, RX, G)
    np.testing.assert_array_equal(low[np.abs(low - base) > 0], base[np.abs(low - base) > 0])  # nothing changed
    assert score_near(low, 0, 18) > 0.9
    # the same segment 4 m tall stands in the way of both rays of that path
    tall = raylaunch.sbr_layer(np.r_[corner(), wall(4, 16, 4, 21, n=300, seed=7, top=4.0)], BOX, TX, RX, G)
    assert score_near(tall, 0, 18) < 0.1
    assert score_near(tall, 22.5, 0) > 0.9  # the other wall's path is untouched


def test_a_tree_crown_over_the_antennas_is_transparent():
    """Points from 3 to 6 m only (a crown over the 1.5 m antennas) across the path to (0, 18): the path
    passes under it. The same crown on a trunk (points from the ground up) blocks."""
    base = raylaunch.sbr_layers(corner(), BOX, TX, RX, G, ("sbr", "sbr_image"))
    rng = np.random.default_rng(9)
    crown = np.c_[rng.uniform(3.5, 4.5, 400), rng.uniform(16, 21, 400), rng.uniform(3.0, 6.0, 400)]
    over = raylaunch.sbr_layers(np.r_[corner(), crown], BOX, TX, RX, G, ("sbr", "sbr_image"))
    for x in base:
        np.testing.assert_array_equal(over[x], base[x])
    trunk = np.c_[rng.uniform(3.5, 4.5, 400), rng.uniform(16, 21, 400), rng.uniform(0.3, 6.0, 400)]
    blocked = raylaunch.sbr_layers(np.r_[corner(), trunk], BOX, TX, RX, G, ("sbr", "sbr_image"))
    assert score_near(blocked["sbr"], 0, 18) < 0.1
    # (sbr_image re-solves the sequences of rays that passed beside the trunk and does not re-check the
    # solved path's visibility: on held-out scenes a visibility check lost more true vertices than false)


def test_reciprocal_bit_for_bit():
    pts = np.r_[corner(1), wall(20, 30, 35, 25, seed=3)]
    np.testing.assert_array_equal(raylaunch.sbr_layer(pts, BOX, TX, RX, G), raylaunch.sbr_layer(pts, BOX, RX, TX, G))


def test_quarter_turn_of_the_world_turns_the_layer():
    """(x, y) -> (40 - y, x) maps the box [0, 40]^2 onto itself and cell (a, b) onto (g - 1 - b, a)."""
    box = np.array([0.0, 0.0, 40.0, 40.0])
    pts = np.r_[wall(0.3, 0.3, 0.3, 39.7, seed=4), wall(0.3, 0.3, 39.7, 0.3, seed=5), wall(20, 30, 35, 25, seed=6)]
    turn = lambda p: np.c_[40.0 - p[..., 1], p[..., 0], p[..., 2]]  # noqa: E731
    a = raylaunch.sbr_layer(pts, box, TX, RX, G)
    b = raylaunch.sbr_layer(turn(pts), box, turn(TX[None])[0], turn(RX[None])[0], G)
    back = np.rot90(b, -1)  # b[g - 1 - j, i] -> [i, j]
    assert (a > 0.5).sum() > 5
    # the turned ray azimuths round differently (miss distances move by ~1e-4 m), and rays that graze a
    # cell corner may fall either side: a few cells only
    assert np.mean(np.abs(a - back) > 0.01) < 0.01
    assert abs(a.sum() - back.sum()) < 0.05 * a.sum()


def test_compiled_equals_python(monkeypatch):
    if not raylaunch.warm_up():
        pytest.skip("numba not installed")
    monkeypatch.setattr(raylaunch, "SBR_RAYS", 120)  # the Python twin is slow
    pts = np.r_[corner(2), wall(20, 30, 35, 25, seed=8)]
    compiled = raylaunch.sbr_layer(pts, BOX, TX, RX, G)
    monkeypatch.setattr(raylaunch, "_launch", raylaunch._launch.py_func)
    monkeypatch.setattr(raylaunch, "_heights", raylaunch._heights.py_func)
    monkeypatch.setattr(raylaunch, "_sbr_grid", raylaunch._sbr_grid.py_func)
    python = raylaunch.sbr_layer(pts, BOX, TX, RX, G)
    assert (compiled > 0).sum() > 10
    np.testing.assert_array_equal(compiled, python)


def test_image_layer_compiled_equals_python(monkeypatch):
    if not raylaunch.warm_up():
        pytest.skip("numba not installed")
    monkeypatch.setattr(raylaunch, "SBR_RAYS", 120)
    pts = np.r_[corner(2), wall(20, 30, 35, 25, seed=8), car_side()]
    both = ("sbr", "sbr_image", "sbr_low")
    compiled = raylaunch.sbr_layers(pts, BOX, TX, RX, G, both)
    for f in ("_launch", "_heights", "_refine", "_sbr_grid"):
        monkeypatch.setattr(raylaunch, f, getattr(raylaunch, f).py_func)
    python = raylaunch.sbr_layers(pts, BOX, TX, RX, G, both)
    assert compiled["sbr_image"].sum() > 5 and compiled["sbr_low"].sum() > 5
    for x in both:
        np.testing.assert_array_equal(compiled[x], python[x])


def test_image_layer_marks_the_corner_vertices_and_little_else():
    L = raylaunch.sbr_layers(corner(), BOX, TX, RX, G, ("sbr_image",))["sbr_image"]
    for x, y in ((0, 18), (22.5, 0), (0, 12), (15, 0)):
        assert score_near(L, x, y, r=0.8) >= 3, (x, y)  # several traced sequences agree on each vertex
    assert score_near(L, 0, 36, r=3) == 0 and score_near(L, 36, 0, r=3) == 0
    assert L[40, 40] == 0
    # only vertex cells, on the two walls (the lines x = 0 and y = 0 fall in cells 1 and 2)
    a, b = np.nonzero(L)
    assert np.all((a <= 2) | (b <= 2))
    np.testing.assert_array_equal(L, np.rint(L))  # counts


def test_image_layer_drops_a_near_miss_past_a_walls_end():
    """Tx (4, 5), Rx (14, 5) over the wall y = 0: the mirror point is (9, 0). A wall that ends at x = 8
    has no specular path; its end still passes a ray 1.6 m from Rx, which sbr (3 m radius) keeps."""
    tx, rx = np.array([4.0, 5.0, 1.5]), np.array([14.0, 5.0, 1.5])
    short = raylaunch.sbr_layers(wall(0, 0, 8, 0, seed=1), BOX, tx, rx, G, ("sbr", "sbr_image"))
    assert score_near(short["sbr"], 8, 0, r=1.0) > 0.01
    assert short["sbr_image"].sum() == 0
    longer = raylaunch.sbr_layers(wall(0, 0, 12, 0, seed=1), BOX, tx, rx, G, ("sbr_image",))["sbr_image"]
    assert score_near(longer, 9, 0, r=0.8) >= 3
    assert score_near(longer, 9, 0, r=2.0) == longer.max()


def test_image_layer_weighs_a_vertex_past_a_walls_end_down(monkeypatch):
    """A vertex that passes only on a neighbour cell (the mirror point (9, 0) lies 0.2 m past the wall's
    end) keeps weight 1; on the whole wall every path passes on its own cell and counts 1 + the bonus.
    Noise-free walls, so the fitted lines are exact."""
    tx, rx = np.array([4.0, 5.0, 1.5]), np.array([14.0, 5.0, 1.5])
    rng = np.random.default_rng(1)
    bonus = raylaunch.IMAGE_OWN_CELL_BONUS
    assert bonus > 0

    def image(x1, bonus):
        monkeypatch.setattr(raylaunch, "IMAGE_OWN_CELL_BONUS", bonus)
        pts = np.c_[np.linspace(0.0, x1, 600), np.zeros(600), rng.uniform(0.5, 5.0, 600)]
        return raylaunch.sbr_layers(pts, BOX, tx, rx, G, ("sbr_image",))["sbr_image"]

    vertex = np.unravel_index(np.argmax(image(12.0, 0.0)), (G, G))
    assert score_near(image(12.0, 0.0), 9, 0, r=0.6) > 0
    for x1, gain in ((12.0, 1.0 + bonus), (8.8, 1.0)):
        plain, weighed = image(x1, 0.0), image(x1, bonus)
        assert plain[vertex] > 0, x1
        np.testing.assert_array_equal(weighed, gain * plain)


def car_side():
    """A car body's side (0.5 to 1.2 m, under the 1.5 m antennas) along y = 26 from x = 15 to 25:
    Tx's image across it is (10, 32), whose line to Rx (30, 12) crosses y = 26 at x = 16."""
    return wall(15, 26, 25, 26, n=300, seed=7, top=1.2)


def test_low_layer_marks_a_car_sides_reflection_and_only_paths_through_low_cells():
    both = raylaunch.sbr_layers(np.r_[corner(), car_side()], BOX, TX, RX, G, ("sbr_image", "sbr_low"))
    assert score_near(both["sbr_low"], 16, 26, r=0.8) >= 3   # the car side's first-order vertex
    assert score_near(both["sbr_image"], 16, 26, r=0.8) == 0  # the first launch passes over the car
    # the walls' own first-order vertices are the first launch's, not this layer's
    assert score_near(both["sbr_image"], 0, 18, r=0.8) >= 3 and score_near(both["sbr_low"], 0, 18, r=0.8) == 0
    assert score_near(both["sbr_image"], 22.5, 0, r=0.8) >= 3 and score_near(both["sbr_low"], 22.5, 0, r=0.8) == 0
    # the car changes nothing in the first launch's layer; with no low surface the layer is empty
    walls = raylaunch.sbr_layers(corner(), BOX, TX, RX, G, ("sbr_image", "sbr_low"))
    np.testing.assert_array_equal(walls["sbr_image"], both["sbr_image"])
    assert walls["sbr_low"].sum() == 0
    # raised above the antennas the same side is a wall: the first launch's, and no longer this layer's
    tall = raylaunch.sbr_layers(np.r_[corner(), wall(15, 26, 25, 26, n=300, seed=7, top=4.0)], BOX, TX, RX, G,
                                ("sbr_image", "sbr_low"))
    assert score_near(tall["sbr_image"], 16, 26, r=0.8) >= 3 and score_near(tall["sbr_low"], 16, 26, r=0.8) == 0


def test_low_layer_reciprocal_bit_for_bit():
    pts = np.r_[corner(1), car_side(), wall(20, 30, 35, 25, seed=3)]
    a = raylaunch.sbr_layers(pts, BOX, TX, RX, G, ("sbr_low",))["sbr_low"]
    b = raylaunch.sbr_layers(pts, BOX, RX, TX, G, ("sbr_low",))["sbr_low"]
    assert a.sum() > 0
    np.testing.assert_array_equal(a, b)


def test_image_layer_reciprocal_bit_for_bit():
    pts = np.r_[corner(1), wall(20, 30, 35, 25, seed=3)]
    for tx, rx in ((TX, RX), (np.array([10.0, 12.0, 1.5]), np.array([10.0, 30.0, 1.6]))):  # also a tie in x
        a = raylaunch.sbr_layers(pts, BOX, tx, rx, G, ("sbr_image",))["sbr_image"]
        b = raylaunch.sbr_layers(pts, BOX, rx, tx, G, ("sbr_image",))["sbr_image"]
        assert a.sum() > 0
        np.testing.assert_array_equal(a, b)


def test_live_features_equal_training_inputs():
    cfg = FeatureConfig()
    rng = np.random.default_rng(4)
    car = np.c_[rng.normal(20, 1, 300), rng.normal(16, 1, 300), rng.uniform(0.3, 1.5, 300)]
    layers = ("sbr", "specular", "sbr_image", "antennas", "sbr_low")
    live = link_features(VehicleCloud(corner(4), cfg), VehicleCloud(np.r_[car, car_side()], cfg), TX, RX, cfg, layers)
    offline = extract_features(corner(4), np.r_[car, car_side()], TX, RX, cfg, layers)
    assert live.maps.shape == (3 + 5, cfg.grid, cfg.grid)
    np.testing.assert_array_equal(live.maps, offline.maps)
    assert live.maps[3].max() > 0.9 and live.maps[5].max() >= 3 and live.maps[7].max() >= 3


def test_layer_needs_points():
    from somv2v.errors import SomError
    from somv2v.scar.features import extra_layers
    with pytest.raises(SomError, match="need"):
        extra_layers(np.zeros((G, G)), BOX, TX, RX, ("sbr",), None)
    with pytest.raises(SomError, match="need"):
        extra_layers(np.zeros((G, G)), BOX, TX, RX, ("sbr_image",), None)
    with pytest.raises(SomError, match="need"):
        extra_layers(np.zeros((G, G)), BOX, TX, RX, ("sbr_low",), None)


# ``sbr_wide``: the same image-method layer from a launch over the link's whole clouds in a box grown past
# each side (raylaunch.wide_box), cropped back to the feature box.

def floor_wall():
    """A facade along y = -8, below BOX (y from -1): outside the feature box, inside the wide one."""
    return wall(-5, -8, 45, -8, n=900, seed=11)


def test_wide_layer_finds_the_path_whose_other_wall_lies_outside_the_box():
    """Tx -> (0, 8) on x = 0 -> (13.3, -8) on y = -8 -> Rx: Tx's image across x = 0 is (-10, 20), across
    y = -8 then (-10, -36), whose line to Rx (30, 12) crosses y = -8 at x = 13.3; back towards (-10, 20)
    it crosses x = 0 at y = 8. Only the launch that has the points of y = -8 can find the vertex (0, 8)."""
    inside = wall(0, 0, 0, 40, seed=2)
    vr_only = raylaunch.sbr_layers(inside, BOX, TX, RX, G, ("sbr_image",))["sbr_image"]
    wide = raylaunch.sbr_wide_layer((inside, floor_wall()), BOX, TX, RX, G)
    assert wide.shape == (G, G)
    assert score_near(vr_only, 0, 8, r=0.8) == 0
    assert score_near(wide, 0, 8, r=0.8) >= 1
    # the first-order vertex (0, 18) is in both
    assert score_near(vr_only, 0, 18, r=0.8) >= 1 and score_near(wide, 0, 18, r=0.8) >= 1


def test_wide_layer_equals_the_vr_layer_when_every_surface_is_inside_the_box():
    pts = np.r_[corner(3), wall(20, 30, 35, 25, seed=3)]
    vr_only = raylaunch.sbr_layers(pts, BOX, TX, RX, G, ("sbr_image",))["sbr_image"]
    assert vr_only.sum() > 0
    np.testing.assert_array_equal(raylaunch.sbr_wide_layer((pts[:500], pts[500:]), BOX, TX, RX, G), vr_only)


def test_wide_layer_reciprocal_bit_for_bit():
    clouds = (np.r_[corner(1), floor_wall()], wall(20, 30, 35, 25, seed=3))
    a = raylaunch.sbr_wide_layer(clouds, BOX, TX, RX, G)
    b = raylaunch.sbr_wide_layer(clouds[::-1], BOX, RX, TX, G)
    assert a.sum() > 0
    np.testing.assert_array_equal(a, b)


def test_wide_rays_layer_is_the_wide_launchs_sbr_and_comes_with_sbr_wide():
    """sbr_wide_rays: the wide launch's miss-distance layer. With every surface inside the box it is the
    VR's sbr bit for bit; asked together with sbr_wide, one launch gives both, each as asked alone;
    A->B equals B->A; the path through the far wall (outside the box) shows in it as in sbr_wide."""
    pts = np.r_[corner(3), wall(20, 30, 35, 25, seed=3)]
    vr = raylaunch.sbr_layers(pts, BOX, TX, RX, G, ("sbr",))["sbr"]
    assert vr.sum() > 0
    np.testing.assert_array_equal(raylaunch.sbr_wide_layers((pts[:500], pts[500:]), BOX, TX, RX, G,
                                                            ("sbr_wide_rays",))["sbr_wide_rays"], vr)
    clouds = (np.r_[wall(0, 0, 0, 40, seed=2)], floor_wall())
    both = raylaunch.sbr_wide_layers(clouds, BOX, TX, RX, G, ("sbr_wide", "sbr_wide_rays"))
    assert list(both) == ["sbr_wide", "sbr_wide_rays"]
    np.testing.assert_array_equal(both["sbr_wide"], raylaunch.sbr_wide_layer(clouds, BOX, TX, RX, G))
    alone = raylaunch.sbr_wide_layers(clouds, BOX, TX, RX, G, ("sbr_wide_rays",))["sbr_wide_rays"]
    np.testing.assert_array_equal(both["sbr_wide_rays"], alone)
    np.testing.assert_array_equal(
        raylaunch.sbr_wide_layers(clouds[::-1], BOX, RX, TX, G, ("sbr_wide_rays",))["sbr_wide_rays"], alone)
    vr_only = raylaunch.sbr_layers(clouds[0], BOX, TX, RX, G, ("sbr",))["sbr"]
    assert score_near(alone, 0, 8, r=0.8) > 0 and score_near(vr_only, 0, 8, r=0.8) == 0


def test_fast_wide_layer_finds_the_far_walls_path_with_half_the_rays_and_is_reciprocal():
    """sbr_wide_fast: half the rays over half the margin; the path through the wall outside the box (within
    a quarter of the box past its side) is still found, A->B equals B->A, and asked together with the
    full-margin layers it comes from its own launch (the same as asked alone)."""
    from somv2v.scar.features import FEATURE_LAYERS, POINT_LAYERS, AROUND_LAYERS
    assert "sbr_wide_fast" in FEATURE_LAYERS and "sbr_wide_fast" in POINT_LAYERS and "sbr_wide_fast" in AROUND_LAYERS
    clouds = (wall(0, 0, 0, 40, seed=2), floor_wall())
    fast = raylaunch.sbr_wide_layers(clouds, BOX, TX, RX, G, ("sbr_wide_fast",))["sbr_wide_fast"]
    assert score_near(fast, 0, 8, r=0.8) >= 1
    np.testing.assert_array_equal(
        raylaunch.sbr_wide_layers(clouds[::-1], BOX, RX, TX, G, ("sbr_wide_fast",))["sbr_wide_fast"], fast)
    mixed = raylaunch.sbr_wide_layers(clouds, BOX, TX, RX, G, ("sbr_wide", "sbr_wide_fast"))
    np.testing.assert_array_equal(mixed["sbr_wide_fast"], fast)
    np.testing.assert_array_equal(mixed["sbr_wide"], raylaunch.sbr_wide_layer(clouds, BOX, TX, RX, G))


def test_wide_box_keeps_the_cells_and_centres_the_box():
    bw, m = raylaunch.wide_box(np.array([0.0, 10.0, 80.0, 50.0]), 80)
    assert m == 40
    np.testing.assert_allclose(bw, [-40.0, -10.0, 120.0, 70.0])   # cells stay 1 x 0.5 m


def test_live_wide_layer_equals_training_inputs_and_needs_the_clouds():
    from somv2v.errors import SomError
    from somv2v.scar.features import extra_layers
    cfg = FeatureConfig()
    a, b = np.r_[corner(4), floor_wall()], wall(20, 30, 35, 25, seed=3)
    layers = ("sbr_image", "sbr_wide", "antennas", "sbr_wide_rays")
    live = link_features(VehicleCloud(a, cfg), VehicleCloud(b, cfg), TX, RX, cfg, layers)
    offline = extract_features(a, b, TX, RX, cfg, layers)
    np.testing.assert_array_equal(live.maps, offline.maps)
    assert live.maps[4].sum() > 0 and live.maps[6].sum() > 0
    for name in ("sbr_wide", "sbr_wide_rays"):
        with pytest.raises(SomError, match="whole LiDAR clouds"):
            extra_layers(offline.maps[0], offline.box, TX, RX, (name,), offline.valid_points)


def test_wide_box_refuses_a_grid_the_launch_cannot_key():
    from somv2v.errors import SomError
    with pytest.raises(SomError, match="over the launch"):
        raylaunch.wide_box(np.array([0.0, 0.0, 10.0, 10.0]), 128)   # 256 cells a side
    assert raylaunch.wide_box(np.array([0.0, 0.0, 10.0, 10.0]), 120)[1] == 60   # 240: fine


def test_halfrays_wide_layer_reaches_past_the_fast_layers_margin_and_is_reciprocal():
    """sbr_wide_halfrays: half the rays over sbr_wide's margin (half the box past each side). A facade
    beyond the fast layer's quarter (y = -16 here; the quarter ends at y = -11.5, the half at -22) adds
    paths to it and none to sbr_wide_fast, which cannot see it; A->B equals B->A; asked with the other
    wide layers it comes from its own launch (the same as asked alone)."""
    from somv2v.scar.features import AROUND_LAYERS, FEATURE_LAYERS, POINT_LAYERS
    assert all("sbr_wide_halfrays" in x for x in (FEATURE_LAYERS, POINT_LAYERS, AROUND_LAYERS))
    near, far = wall(0, 0, 0, 40, seed=2), wall(-10, -16, 50, -16, n=1200, seed=12)

    def layer(name, clouds, tx=TX, rx=RX):
        return raylaunch.sbr_wide_layers(clouds, BOX, tx, rx, G, (name,))[name]

    half, half_near = layer("sbr_wide_halfrays", (near, far)), layer("sbr_wide_halfrays", (near, near[:0]))
    assert half.sum() > half_near.sum() > 0   # the far facade's paths, seen through the near wall's cells
    np.testing.assert_array_equal(layer("sbr_wide_fast", (near, far)), layer("sbr_wide_fast", (near, near[:0])))
    np.testing.assert_array_equal(layer("sbr_wide_halfrays", (far, near), RX, TX), half)
    mixed = raylaunch.sbr_wide_layers((near, far), BOX, TX, RX, G, ("sbr_wide", "sbr_wide_fast", "sbr_wide_halfrays"))
    np.testing.assert_array_equal(mixed["sbr_wide_halfrays"], half)
    np.testing.assert_array_equal(mixed["sbr_wide"], layer("sbr_wide", (near, far)))


@pytest.mark.parametrize("name", ["sbr_wide_coarse", "sbr_wide_coarse_fast"])
def test_coarse_wide_layers_reach_the_whole_margin_on_cells_of_two_by_two(name):
    """sbr_wide_coarse(_fast): sbr_wide's margin launched on cells of 2 x 2 feature cells, each launch
    cell's score repeated over its four. The facade beyond the fast layer's quarter adds paths; the layer
    is constant on each 2 x 2 block, reciprocal, and refuses a grid that does not split into such cells."""
    from somv2v.errors import SomError
    from somv2v.scar.features import AROUND_LAYERS, FEATURE_LAYERS, POINT_LAYERS
    assert all(name in x for x in (FEATURE_LAYERS, POINT_LAYERS, AROUND_LAYERS))
    near, far = wall(0, 0, 0, 40, seed=2), wall(-10, -16, 50, -16, n=1200, seed=12)

    def layer(clouds, tx=TX, rx=RX, g=G):
        return raylaunch.sbr_wide_layers(clouds, BOX, tx, rx, g, (name,))[name]

    both, near_only = layer((near, far)), layer((near, near[:0]))
    assert both.shape == (G, G) and both.sum() > near_only.sum() > 0
    blocks = both.reshape(G // 2, 2, G // 2, 2)
    assert (blocks == blocks[:, :1, :, :1]).all()   # each launch cell's score on its four feature cells
    np.testing.assert_array_equal(layer((far, near), RX, TX), both)
    with pytest.raises(SomError, match="does not split into launch cells of 2 x 2"):
        layer((near, far), g=G + 1)
