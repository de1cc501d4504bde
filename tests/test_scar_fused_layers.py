"""The extra layers of one link in one compiled pass (specular.link_layers, issue 13).

The shipped model was trained on the layers as ``numpy_extra_layers`` computes them (today's
code: numpy plus specular's compiled sums and march); the live node now takes the fused kernel on
the clouds' columns and VR masks. On real simulated frames of the crossroad the two must agree to
float32 rounding (on the project machine: bit for bit), the live node's layers must equal the
offline ones (extract_features / extra_layers on the PointStore's points) bit for bit, and the
kernel's Python twin must give the compiled numbers.
"""
import itertools

import numpy as np
import pytest

from nodes.lidar_sim import Sim, to_msg
from nodes.scar import FramePipeline, select_links
from somv2v.scar import features_kernel, specular
from somv2v.scar.features import (FeatureConfig, VehicleCloud, extra_layers, extract_features, link_features,
                                  numpy_extra_layers, vr_major_axis)
from somv2v.world.lidar import sensor_to_world

SHIPPED = ("specular", "specular2", "antennas", "excess")
ALL_FUSED = SHIPPED + ("mirror", "occupancy", "cell_size")


@pytest.fixture(scope="module")
def sim():
    if not (features_kernel.warm_up() and specular.warm_up()):
        pytest.skip("numba is not installed")
    return Sim(vtd="high")


def frame(sim, snapshot):
    cfg = FeatureConfig()
    scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(snapshot)}
    clouds = {v: VehicleCloud.from_scan(s.points, s.pose, cfg) for v, s in scans.items()}
    return scans, clouds, cfg


def within_float32_rounding(a, b):
    """|a - b| at most one float32 ulp of the larger, cell by cell (0 where both are 0)."""
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    return np.abs(a.astype(np.float64) - b) <= np.spacing(np.maximum(np.abs(a), np.abs(b)))


@pytest.mark.parametrize("snapshot", [1, 400, 1200])
def test_fused_layers_equal_the_layers_the_model_was_trained_on(sim, snapshot):
    """Every pair of a real frame: the live node's fused layers against today's numpy_extra_layers on
    the gathered valid points (float32, as the PointStore feeds training)."""
    scans, clouds, cfg = frame(sim, snapshot)
    surfaces = differ = 0
    for a, b in itertools.combinations(sorted(scans), 2):
        ta, tb = scans[a].pose[:3], scans[b].pose[:3]
        f = link_features(clouds[a], clouds[b], ta, tb, cfg, ALL_FUSED)
        today = numpy_extra_layers(f.maps[0], f.box, ta, tb, ALL_FUSED, f.valid_points)
        ok = within_float32_rounding(f.maps[3:], today)
        assert ok.all(), (a, b, [ALL_FUSED[k] for k in np.unique(np.nonzero(~ok)[0])])
        differ += int((f.maps[3:] != today).sum())
        surfaces += int((f.maps[3] > 0).sum())
    assert surfaces > 1000  # the frames do hold LiDAR surfaces (not a test of empty maps)
    # on the machine the model was trained on the two agree bit for bit; a CPU whose numpy exp / atan2 /
    # cos / sin round otherwise may differ by an ulp in a few cells
    assert differ <= 0.001 * 15 * 8 * 6400, differ


@pytest.mark.parametrize("snapshot", [400, 1200])
def test_live_layers_equal_the_offline_ones_bit_for_bit(sim, snapshot):
    """The node (clouds + VR masks, no gathered points) against extract_features on the whole
    world-frame clouds, and against extra_layers on the stored sample (float16 maps, float32 box and
    antennas, float64 valid points, as PointStore.extra_layers gets them)."""
    scans, clouds, cfg = frame(sim, snapshot)
    links = select_links(sim.scenario, "all")

    class Recorder:
        layers = SHIPPED
        maps = []

        def predict(self, maps, boxes):
            self.maps.append(maps)
            return np.zeros((len(maps), 10, 10), np.float32)

    out = FramePipeline(links, Recorder(), reuse_reverse=False, threads=2).run(scans, 1)
    assert len(out) == 18
    world = {v: sensor_to_world(s.points, s.pose) for v, s in scans.items()}
    for m, maps in zip(out, Recorder.maps[0]):
        ta, tb = scans[m.tx].pose[:3], scans[m.rx].pose[:3]
        want = extract_features(world[m.tx], world[m.rx], ta, tb, cfg, SHIPPED)
        assert np.array_equal(maps, want.maps), m.link
        stored = extra_layers(want.maps[0].astype(np.float16), want.box.astype(np.float32), ta.astype(np.float32),
                              tb.astype(np.float32), SHIPPED, want.valid_points.astype(np.float64))
        assert np.array_equal(stored, maps[3:]), m.link


RAYS = ("sbr", "sbr_image", "sbr_low")


@pytest.mark.parametrize("snapshot", [400, 1200])
def test_ray_layers_from_the_fused_sums_equal_the_gathered_points_bit_for_bit(sim, snapshot, monkeypatch):
    """The ray layers (sbr, sbr_image, sbr_low) take the surface sums of link_layers' pass and the heights of the clouds' own
    columns (no points gathered); training's path gathered the valid float32 points first."""
    from somv2v.scar import raylaunch
    scans, clouds, cfg = frame(sim, snapshot)
    layers = ("specular",) + RAYS
    lit = low = 0
    for a, b in itertools.combinations(sorted(scans), 2):
        ta, tb = scans[a].pose[:3], scans[b].pose[:3]
        with monkeypatch.context() as m:
            m.setattr(raylaunch, "sbr_layers", None)   # the gathered-points entry: not on the live path
            f = link_features(clouds[a], clouds[b], ta, tb, cfg, layers, keep_points=False)
        g = link_features(clouds[a], clouds[b], ta, tb, cfg, layers)
        today = numpy_extra_layers(g.maps[0], g.box, ta, tb, layers, g.valid_points)
        np.testing.assert_array_equal(f.maps[4:], today[1:], err_msg=f"{a}-{b}")
        lit += int((f.maps[5] > 0).sum())
        low += int((f.maps[6] > 0).sum())
    assert lit > 100 and low > 10


def test_the_live_path_gathers_no_points_and_the_numpy_twin_gives_the_same_layers(sim, monkeypatch):
    scans, clouds, cfg = frame(sim, 400)
    ta, tb = scans["Car1"].pose[:3], scans["Car4"].pose[:3]
    fused = link_features(clouds["Car1"], clouds["Car4"], ta, tb, cfg, SHIPPED + ("occupancy",), keep_points=False)
    assert fused.valid_points.shape == (0, 3) and fused.n_valid > 1000
    # before the kernel is compiled (a node's first frames) or without numba: numpy on gathered points
    monkeypatch.setattr(specular, "fused_ready", lambda: False)
    twin = link_features(clouds["Car1"], clouds["Car4"], ta, tb, cfg, SHIPPED + ("occupancy",), keep_points=False)
    assert within_float32_rounding(fused.maps, twin.maps).all()
    assert np.array_equal(fused.maps[:3], twin.maps[:3]) and np.array_equal(fused.maps[-1], twin.maps[-1])


def test_layers_in_any_order_and_mixed_with_numpy_ones_land_in_their_channels(sim):
    scans, clouds, cfg = frame(sim, 800)
    ta, tb = scans["Car2"].pose[:3], scans["Car3"].pose[:3]
    layers = ("cell_size", "excess", "occupancy", "mirror", "specular2", "antennas", "specular")
    f = link_features(clouds["Car2"], clouds["Car3"], ta, tb, cfg, layers)
    assert f.maps.shape == (3 + 8, 80, 80)
    today = numpy_extra_layers(f.maps[0], f.box, ta, tb, layers, f.valid_points)
    assert within_float32_rounding(f.maps[3:], today).all()
    assert (f.maps[3 + 5] < 1).sum() > 50 and f.maps[3 + 6].max() > 0.5   # mirror and specular2 are not blank


def test_compiled_kernel_equals_its_python_twin(sim):
    """One real pair, every fused layer: the compiled kernel and its py_func (the per-cell formulas as
    Python, with libm's exp / atan2 / cos / sin as in the compiled one; the sums and the march it calls
    have their own twin tests in test_scar_specular.py). Held to float32 rounding, not bit equality
    (equal bit for bit here): LLVM may call other libm entry points than CPython's math."""
    scans, clouds, cfg = frame(sim, 400)
    a, b = clouds["Car1"], clouds["Car2"]
    ta, tb = scans["Car1"].pose[:3], scans["Car2"].pose[:3]
    major = vr_major_axis(float(np.linalg.norm(tb - ta)), cfg)
    ma, *_ = features_kernel.vr_box(a, ta, tb, major)
    mb, *_ = features_kernel.vr_box(b, ta, tb, major)
    box = link_features(a, b, ta, tb, cfg).box
    args = ((a.x, a.y, ma), (b.x, b.y, mb))
    outs = []
    for kernel in (specular._link_layers, specular._link_layers.py_func):
        out = np.full((8, 80, 80), np.nan, np.float32)
        real = specular._link_layers
        specular._link_layers = kernel
        try:
            specular.link_layers(args, box, ta, tb, {x: i for i, x in enumerate(ALL_FUSED)}, out,
                                 link_features(a, b, ta, tb, cfg).maps[0])
        finally:
            specular._link_layers = real
        outs.append(out)
    assert not np.isnan(outs[0]).any() and (outs[0][0] > 0.5).sum() > 20
    assert within_float32_rounding(outs[0], outs[1]).all()


def test_the_point_order_and_the_float32_cast_are_the_training_inputs(sim):
    """What the kernel must keep: Tx's points then Rx's, each coordinate through float32. The float64
    coordinates, or Rx's points first, give other layers (so the equality tests above can fail)."""
    # a pair where a few cells hold points of both clouds (the sum order shows in 3 cells of the 60 pairs of
    # snapshots 1, 400, 800, 1200; this pair has 2 of them)
    scans, clouds, cfg = frame(sim, 1200)
    a, b = clouds["Car4"], clouds["Car6"]
    ta, tb = scans["Car4"].pose[:3], scans["Car6"].pose[:3]
    f = link_features(a, b, ta, tb, cfg, ("mirror",))
    major = vr_major_axis(float(np.linalg.norm(tb - ta)), cfg)
    ma, *_ = features_kernel.vr_box(a, ta, tb, major)
    mb, *_ = features_kernel.vr_box(b, ta, tb, major)
    valid64 = np.r_[a.points[ma], b.points[mb]]
    assert np.array_equal(numpy_extra_layers(f.maps[0], f.box, ta, tb, ("mirror",), valid64)[0], f.maps[3])
    f32 = lambda v: np.asarray(v, np.float32).astype(np.float64)  # noqa: E731
    n, _, _, th = specular.surface_stats(valid64, f32(f.box), 80)
    r64 = specular.first_order_residual(n, th, f32(f.box), f32(ta), f32(tb), 80).astype(np.float32)
    assert not np.array_equal(r64, f.maps[3])   # float64 sums: not the training inputs
    swapped = np.empty((1, 80, 80), np.float32)
    specular.link_layers(((b.x, b.y, mb), (a.x, a.y, ma)), f.box, ta, tb, {"mirror": 0}, swapped)
    assert not np.array_equal(swapped[0], f.maps[3])   # Rx's points first: other sums


NO_NUMBA = """
import sys
sys.modules["numba"] = None   # import numba raises ImportError
import numpy as np
from nodes.lidar_sim import Sim, to_msg
from nodes.scar import FramePipeline, select_links
from somv2v.scar import features_kernel, specular
from somv2v.scar.features import FeatureConfig, VehicleCloud, link_features
sim = Sim(vtd="high")
scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(400)}

class Recorder:
    layers = ("specular", "specular2", "antennas", "excess")
    def predict(self, maps, boxes):
        self.maps = maps
        return np.zeros((len(maps), 10, 10), np.float32)

model = Recorder()
FramePipeline(select_links(sim.scenario, ["Car1-Car4", "Car2-Car3"]), model, threads=2).run(scans, 1)
assert not features_kernel.AVAILABLE and not specular.AVAILABLE
np.save(sys.argv[1], model.maps)
"""


def test_without_numba_the_node_gives_the_same_layers(sim, tmp_path):
    """numba is optional: without it the node's layers come from numpy (and the march as Python)."""
    import os
    import subprocess
    import sys
    out = tmp_path / "maps.npy"
    subprocess.run([sys.executable, "-c", NO_NUMBA, str(out)], check=True, timeout=300,
                   env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(400)}

    class Recorder:
        layers = SHIPPED

        def predict(self, maps, boxes):
            self.maps = maps
            return np.zeros((len(maps), 10, 10), np.float32)

    model = Recorder()
    FramePipeline(select_links(sim.scenario, ["Car1-Car4", "Car2-Car3"]), model, threads=2).run(scans, 1)
    numpy_maps = np.load(out)
    assert numpy_maps.shape == model.maps.shape == (2, 7, 80, 80)
    assert within_float32_rounding(numpy_maps, model.maps).all()
    assert np.array_equal(numpy_maps[:, :3], model.maps[:, :3])


def test_the_wide_ray_layer_live_equals_the_point_stores_bit_for_bit(sim):
    """sbr_wide on a real frame: the live node's clouds (VehicleCloud.from_scan) against what training
    feeds it (PointStore: sensor_to_world, height_filter, float32), every pair."""
    from somv2v.scar import raylaunch
    from somv2v.scar.features import height_filter
    if not raylaunch.warm_up():
        pytest.skip("numba is not installed")
    scans, clouds, cfg = frame(sim, 400)
    stored = {v: height_filter(sensor_to_world(s.points, s.pose), cfg).astype(np.float32) for v, s in scans.items()}
    lit = 0
    for a, b in itertools.combinations(sorted(scans), 2):
        ta, tb = scans[a].pose[:3], scans[b].pose[:3]
        f = link_features(clouds[a], clouds[b], ta, tb, cfg, ("sbr_image", "sbr_wide"))
        off = extra_layers(f.maps[0].astype(np.float16), f.box.astype(np.float32), ta.astype(np.float32),
                           tb.astype(np.float32), ("sbr_image", "sbr_wide"), f.valid_points.astype(np.float64),
                           (stored[a], stored[b]))
        np.testing.assert_array_equal(f.maps[3:], off, err_msg=f"{a}-{b}")
        lit += int((f.maps[4] > 0).sum())
    assert lit > 50


@pytest.mark.parametrize("snapshot", [1, 400, 1200])
def test_the_wide_layer_read_in_place_equals_the_gathered_points_bit_for_bit(sim, snapshot):
    """raylaunch.sbr_wide_layer (one compiled pass per whole cloud, issue 13) against the path before it
    (mask, gather, float32 cast, sbr_layers), every pair of a real frame, on the live node's float64
    clouds and on the point store's float32 ones."""
    from somv2v.scar import raylaunch
    if not raylaunch.warm_up():
        pytest.skip("numba is not installed")
    scans, clouds, cfg = frame(sim, snapshot)
    lit = 0
    for a, b in itertools.combinations(sorted(scans), 2):
        ta, tb = scans[a].pose[:3], scans[b].pose[:3]
        box = link_features(clouds[a], clouds[b], ta, tb, cfg, (), keep_points=False).box
        for around in ((clouds[a].points, clouds[b].points),
                       (clouds[a].points.astype(np.float32), clouds[b].points.astype(np.float32))):
            now = raylaunch.sbr_wide_layer(around, box, ta, tb, cfg.grid)
            before = raylaunch.sbr_wide_layer_gathered(around, box, ta, tb, cfg.grid)
            np.testing.assert_array_equal(now, before, err_msg=f"{a}-{b} {around[0].dtype}")
        lit += int((now > 0).sum())
    assert lit > 50  # the layer is not empty on these frames


@pytest.mark.parametrize("snapshot", [1, 400, 1200])
def test_the_launch_stopped_past_the_receiver_equals_the_whole_march(sim, snapshot):
    """raylaunch._launch marches the segment after the last bounce only as far as it matters (issue 13);
    on the VR's grid and on the wide one of every pair of a real frame, from Tx and from Rx, the
    per-depth misses and the captured sequence keys equal the whole march's bit for bit."""
    from somv2v.scar import raylaunch as rl
    if not rl.warm_up():
        pytest.skip("numba is not installed")
    scans, clouds, cfg = frame(sim, snapshot)
    captured = 0
    for a, b in itertools.combinations(sorted(scans), 2):
        ta, tb = scans[a].pose[:3], scans[b].pose[:3]
        f = link_features(clouds[a], clouds[b], ta, tb, cfg, ())
        wide, m = rl.wide_box(f.box, cfg.grid)
        for box, g, pts in ((f.box, cfg.grid, f.valid_points),
                            (wide, cfg.grid + 2 * m, np.concatenate([clouds[a].points, clouds[b].points]))):
            inputs = rl.launch_inputs(pts, box, ta, tb, g)
            for s, e in ((ta, tb), (tb, ta)):
                out = [rl.launch(inputs, box, s, e, full_march=full) for full in (True, False)]
                np.testing.assert_array_equal(out[0][0], out[1][0], err_msg=f"{a}-{b} misses, grid {g}")
                np.testing.assert_array_equal(out[0][1], out[1][1], err_msg=f"{a}-{b} keys, grid {g}")
                captured += int(np.isfinite(out[0][0][rl.SBR_DEPTH - 1]).sum())
    assert captured > 50  # third-order paths were captured: the cut segment was exercised


@pytest.mark.parametrize("snapshot", [1, 400, 1200])
def test_the_second_order_march_that_skips_empty_cells_equals_the_plain_march(sim, snapshot):
    """specular._second_order skips the steps its chessboard-distance map says meet no surface cell
    (issue 13); on every pair of a real frame its residuals equal, bit for bit, those of the plain
    march that tests every step (an all-zero map), and some steps were skipped."""
    scans, clouds, cfg = frame(sim, snapshot)
    g, paths = cfg.grid, 0
    for a, b in itertools.combinations(sorted(scans), 2):
        ta, tb = scans[a].pose[:3], scans[b].pose[:3]
        f = link_features(clouds[a], clouds[b], ta, tb, cfg, ())
        n, mx, my, th = specular.surface_stats(f.valid_points, f.box, g)
        grid = [np.ascontiguousarray(np.nan_to_num(np.asarray(v, np.float64)).reshape(g, g)) for v in (n, mx, my, th)]
        skip = specular._chessboard(grid[0] >= specular.MIN_POINTS)
        outs = []
        for sk in (skip, np.zeros_like(skip)):
            out = np.ones((g, g))
            specular._second_order(*grid, np.asarray(f.box, np.float64), ta[0], ta[1], tb[0], tb[1],
                                   specular.SECOND_ORDER_HITS, float(specular.MIN_POINTS), out, sk)
            outs.append(out)
        np.testing.assert_array_equal(outs[0], outs[1], err_msg=f"{a}-{b}")
        assert (skip >= 2).mean() > 0.5   # most cells lie two or more from a surface: the skip was taken
        paths += int((outs[0] < 1).sum())
    assert paths > 500   # second-order paths were found (not a test of empty grids)


def test_the_shipped_wide_model_runs_in_the_node_pipeline(sim):
    """somv2v/data/scar_wide.onnx (the sbr_wide model shipped beside the default, since the seventh session
    without the VR's launch) on a real frame of all 18 links:
    the node computes its layers (the whole clouds included) and predicts finite densities, some non-zero."""
    from nodes.scar_model import SHIPPED as DEFAULT
    from somv2v.scar.infer import ScarModel
    path = DEFAULT.parent / "scar_wide.onnx"
    model = ScarModel.load(str(path))
    assert "sbr_wide" in model.layers and "sbr_image" not in model.layers
    from somv2v.scar.raylaunch import RAY_LAYERS
    assert not set(model.layers) & set(RAY_LAYERS)   # one launch, the wide one: no VR launch beside it
    scans, _, _ = frame(sim, 400)
    out = FramePipeline(select_links(sim.scenario, "all"), model, threads=2).run(scans, 1)
    dens = np.stack([m.density for m in out])
    assert len(out) == 18 and np.isfinite(dens).all() and (dens > 0).sum() > 18
