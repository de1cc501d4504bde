"""The scar node's fast feature path (one prepared cloud per vehicle, filter before the transform,
issue 13) gives exactly the features of the reference path (extract_features on each link's two
whole world-frame clouds), on real simulated frames of the crossroad."""
import numpy as np
import pytest

from nodes.lidar_sim import Sim, to_msg
from nodes.scar import FramePipeline, select_links
from somv2v.scar.features import FeatureConfig, extract_features
from somv2v.world.lidar import sensor_to_world


class Recorder:
    layers = ()

    def __init__(self):
        self.maps = []

    def predict(self, maps, boxes):
        self.maps.append((maps, boxes))
        return np.zeros((len(maps), 10, 10), np.float32)


@pytest.fixture(scope="module")
def sim():
    return Sim(vtd="high")


@pytest.mark.parametrize("kernel", [True, False], ids=["numba", "numpy"])
@pytest.mark.parametrize("snapshot", [1, 400, 1200])
def test_fast_features_equal_the_reference_path_on_real_frames(sim, snapshot, kernel, monkeypatch):
    from somv2v.scar import features_kernel
    if kernel and not features_kernel.warm_up():
        pytest.skip("numba is not installed")
    monkeypatch.setattr(features_kernel, "AVAILABLE", kernel)
    scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(snapshot)}
    links = select_links(sim.scenario, "all")
    model = Recorder()
    pipe = FramePipeline(links, model, reuse_reverse=False, threads=1)
    out = pipe.run(scans, 1)
    assert len(out) == len(links) == 18
    world = {v: sensor_to_world(s.points, s.pose) for v, s in scans.items()}  # the whole clouds, unfiltered
    for m in out:
        want = extract_features(world[m.tx], world[m.rx], scans[m.tx].pose[:3], scans[m.rx].pose[:3], FeatureConfig())
        assert np.array_equal(m.features, want.maps), m.link
        assert np.array_equal(m.box, want.box) and m.n_valid == want.n_valid, m.link


def test_prefilter_off_gives_the_same_features(sim):
    scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(50)}
    links = select_links(sim.scenario, ["Car1-Car2", "Car3-Car6"])
    a = FramePipeline(links, Recorder(), prefilter=True, threads=1).run(scans, 1)
    b = FramePipeline(links, Recorder(), prefilter=False, threads=1).run(scans, 1)
    for x, y in zip(a, b):
        assert np.array_equal(x.features, y.features) and np.array_equal(x.box, y.box)


def test_the_kernel_keeps_the_valid_points_when_asked(sim):
    from somv2v.scar.features import VehicleCloud, link_features
    scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(400)}
    cfg = FeatureConfig()
    a, b = (VehicleCloud(sensor_to_world(scans[v].points, scans[v].pose), cfg) for v in ("Car1", "Car4"))
    f = link_features(a, b, scans["Car1"].pose[:3], scans["Car4"].pose[:3], cfg)
    want = extract_features(a.points, b.points, scans["Car1"].pose[:3], scans["Car4"].pose[:3], cfg)
    assert f.n_valid == len(f.valid_points) == want.n_valid > 100
    assert np.array_equal(f.valid_points, want.valid_points) and np.array_equal(f.maps, want.maps)


@pytest.mark.parametrize("infer_threads", [1, 2])
def test_split_inference_equals_the_one_batched_call(sim, infer_threads):
    """infer_split (each feature thread infers its own pairs) publishes the same densities, features
    and boxes as features for all pairs, then one batched inference, with the shipped model and its
    layers, on real frames; and each of its threads really got a share of the pairs (the odd pair's
    row inferred by the thread with fewer pairs)."""
    from nodes.scar_model import load_model
    model = load_model(None, infer_threads)
    links = select_links(sim.scenario, "all")
    batched = FramePipeline(links, model, threads=2, split_infer=False)
    split = FramePipeline(links, model, threads=2, split_infer=True, balance=False)
    balanced = FramePipeline(links, model, threads=2, split_infer=True)
    calls = []
    real = model.predict
    model.predict = lambda maps, boxes: (calls.append(len(maps)), real(maps, boxes))[1]
    for snapshot in (1, 700, 701):
        scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(snapshot)}
        calls.clear()
        a = batched.run(scans, 1)
        assert calls == [9]
        calls.clear()
        b = split.run(scans, 1)
        # 9 pairs on 2 threads: 5 and 4 features, 4 + 4 rows inferred, the fifth handed to the other thread
        assert sorted(calls) == [1, 4, 4]
        calls.clear()
        c = balanced.run(scans, 1)
        # one queue: each thread infers the rows it made, in one call
        assert len(calls) in (1, 2) and sum(calls) == 9
        assert [m.link for m in a] == [m.link for m in b] == [m.link for m in c] and len(a) == 18
        for x, y, z in zip(a, b, c):
            assert np.array_equal(x.density, y.density) and np.array_equal(x.density, z.density), x.link
            assert np.array_equal(x.features, y.features) and np.array_equal(x.box, y.box), x.link
            assert np.array_equal(x.features, z.features) and np.array_equal(x.box, z.box), x.link
        assert np.abs(np.stack([m.density for m in a])).sum() > 0
    assert len(balanced.pair_seconds) == 9 and all(t > 0 for t in balanced.pair_seconds.values())


def test_balanced_threads_take_the_longest_pair_first_and_share_the_rest(sim):
    """balance: from the second frame on, the pair that took longest goes first, and the other thread
    takes the short pairs meanwhile (every n-th pair would have given the long pair's thread 4 more).
    The pairs' costs are made by sleeping in the feature call, 300 ms for one pair and 5 ms for the others
    (the other thread's eight short pairs take ~60 ms: ample room on a loaded machine)."""
    import threading
    import time as _time
    links = select_links(sim.scenario, "all")
    pipe = FramePipeline(links, Recorder(), threads=2, split_infer=True)
    real = pipe._features
    slow = ("Car3", "Car6")
    taken = []

    def features(world, scans, tx, rx):
        taken.append((threading.get_ident(), tuple(sorted((tx, rx)))))
        _time.sleep(0.3 if tuple(sorted((tx, rx))) == slow else 0.005)
        return real(world, scans, tx, rx)

    pipe._features = features
    scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(400)}
    pipe.run(scans, 1)      # the first frame times the pairs
    assert max(pipe.pair_seconds, key=pipe.pair_seconds.get) == slow
    taken.clear()
    out = pipe.run(scans, 2)
    assert len(out) == 18 and len(taken) == 9
    by_thread = {}
    for ident, pair in taken:
        by_thread.setdefault(ident, []).append(pair)
    # the slow pair's thread took nothing else: it took the slow pair first, and the other thread the rest
    assert [slow] in by_thread.values()


def test_pinned_feature_threads_each_keep_one_cpu_of_the_process():
    """pin_threads: each pool thread is bound to one CPU of the process's set, the two on different
    CPUs where the process has two; the main thread keeps its whole set."""
    import os
    import threading
    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no thread affinity on this OS")
    mine = os.sched_getaffinity(0)
    pipe = FramePipeline([], None, threads=2, pin_threads=True)
    barrier = threading.Barrier(2)

    def where(_):
        barrier.wait(timeout=10)   # both pool threads at once, so each reports its own affinity
        return frozenset(os.sched_getaffinity(0))

    got = list(pipe.pool.map(where, range(2)))
    assert all(len(c) == 1 and c <= mine for c in got)
    assert len(set(got)) == min(2, len(mine))
    assert os.sched_getaffinity(0) == mine
    unpinned = FramePipeline([], None, threads=2)
    assert unpinned.pool.submit(lambda: os.sched_getaffinity(0)).result() == mine


def test_pin_threads_auto_pins_where_the_process_has_no_more_cpus_than_feature_threads():
    from nodes.scar import resolve_pin_threads
    assert resolve_pin_threads("auto", 2, cpus=2) and resolve_pin_threads("auto", 2, cpus=1)
    assert not resolve_pin_threads("auto", 2, cpus=16) and not resolve_pin_threads("auto", 1, cpus=1)
    assert resolve_pin_threads(True, 2, cpus=16) and not resolve_pin_threads(False, 2, cpus=2)


def test_the_simulator_scans_as_late_as_its_recent_sweeps_allow():
    from nodes.lidar_sim import scan_lead
    assert scan_lead([], 10.0) == pytest.approx(0.1)                  # no sweep yet: right after the last frame
    assert scan_lead([0.020, 0.025], 10.0) == pytest.approx(0.060)    # twice the slowest + 10 ms
    assert scan_lead([0.060], 10.0) == pytest.approx(0.1)             # never more than a period
    assert scan_lead([0.020], 10.0, lead_ms=30) == pytest.approx(0.030)
