"""Shared fixtures: the shipped scenario, its world, and a small dataset built once per run."""

import importlib.util
from pathlib import Path

import pytest

HAVE_SIONNA = importlib.util.find_spec("sionna") is not None
HAVE_TORCH = importlib.util.find_spec("torch") is not None


@pytest.fixture(scope="session")
def scenario():
    from somv2v.world.scenario import load_scenario
    return load_scenario()


@pytest.fixture(scope="session")
def world_low(scenario):
    from somv2v.world.scene import World
    return World(scenario, "low")


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory, scenario):
    """Snapshots 1-6 of the low VTD, ray traced: 108 samples (about 15 s on 2 cores)."""
    if not HAVE_SIONNA:
        pytest.skip("needs Sionna RT (the `rt` extra)")
    from somv2v.world.dataset import BuildConfig, build_dataset
    root = tmp_path_factory.mktemp("ds")
    cfg = BuildConfig(split_block=2, split_guard=0, rt_samples_per_src=20_000)
    build_dataset(root, scenario, ["low"], list(range(1, 7)), cfg, workers=1, progress=False)
    return Path(root), cfg
