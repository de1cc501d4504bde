"""Shared fixtures: the shipped scenario, its world, a small dataset built once per run, and a master on a free port."""

import importlib.util
import threading
from pathlib import Path

import pytest
from tests.master_wait import wait_for_master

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


@pytest.fixture
def bus(monkeypatch):
    """A master in a thread of the test process, on a free port (SOMV2V_MASTER_URI points at it); its URI.
    Modules that need it in a process of its own define their own `bus`."""
    from runtime import master
    from runtime.graph import free_port
    uri = f"tcp://127.0.0.1:{free_port()}"
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    stop = threading.Event()
    th = threading.Thread(target=master.serve, kwargs={"uri": uri, "should_stop": stop.is_set}, daemon=True)
    th.start()
    wait_for_master(uri, 5)
    yield uri
    stop.set()
    th.join(5)
