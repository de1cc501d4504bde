"""benchmarks/bench_scar_frame.py's per-stage split of the scar node's features (issue 13: where the time goes).

The split times the compiled stages by wrapping the module functions the feature code calls; a stage the
code no longer reaches through its module (imported by name, renamed) would silently read 0 ms, and a
wrapper left in place would slow every later caller. Both are checked here, on one real frame.
"""
import importlib

import numpy as np
import pytest

from nodes.lidar_sim import Sim, to_msg
from nodes.scar import FramePipeline, select_links
from somv2v.scar import features_kernel, raylaunch, specular
from tests.benchmark_scripts import load_benchmark

LAYERS = ("specular", "specular2", "sbr_wide_fast", "antennas", "excess")  # the shipped default's


class Recorder:
    layers = LAYERS

    def predict(self, maps, boxes):
        return np.zeros((len(maps), 10, 10), np.float32)


def test_stage_split_times_every_stage_and_leaves_the_code_as_it_found_it():
    if not (features_kernel.warm_up() and specular.warm_up() and raylaunch.warm_up()):
        pytest.skip("numba is not installed")
    bench = load_benchmark("bench_scar_frame")
    sim = Sim(vtd="high")
    scans = {s.vehicle: to_msg(s, 0) for s in sim.scans(400)}
    links = select_links(sim.scenario, "all")
    pipe = FramePipeline(links, Recorder(), threads=1)
    pairs = sorted({tuple(sorted((tx, rx))) for _, tx, rx in links})
    originals = {(mod, name): getattr(importlib.import_module(mod), name) for mod, name, _ in bench.STAGES}
    world = {v: pipe.world_points(s) for v, s in scans.items()}
    before = [pipe._features(world, scans, a, b).maps for a, b in pairs]

    split = bench.stage_split([scans], pipe, pairs, repeats=1)

    for _, _, label in bench.STAGES:
        assert split[label] > 0, label       # the feature code reached the stage through its module
    parts = [v for k, v in split.items() if not k.startswith("all")]
    assert sum(parts) == pytest.approx(split["all (clouds + pairs)"], rel=1e-9)
    for (mod, name), fn in originals.items():
        assert getattr(importlib.import_module(mod), name) is fn, (mod, name)
    after = [pipe._features(world, scans, a, b).maps for a, b in pairs]
    assert all(np.array_equal(x, y) for x, y in zip(before, after))
