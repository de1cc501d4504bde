"""The sharded graph (issue 13): scar in 2 workers and channel in 3, set by one parameter each,
delivers exactly what the unsharded graph (1 + 1) delivers, ChannelState for ChannelState, on a
replayed LiDAR bag of the crossroad's 18 links. Replayed below 1x so that neither graph skips a
frame: a skipped frame changes a link's later states (its scatterers persist), which would be a
difference of load, not of sharding."""
import numpy as np
import pytest

from runtime.client import all_link_names
from runtime.graph import GraphRun

SECONDS = 2.0
pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def lidar_bag(tmp_path_factory):
    from nodes.lidar_sim import simulate_to_bag
    path = tmp_path_factory.mktemp("sharded") / "crossroad_2s.mcap"
    simulate_to_bag(path, seconds=SECONDS, vtd="high", first_snapshot=400)
    return path


def run(bag, scar_workers, channel_workers):
    links = all_link_names()
    with GraphRun(links, channel_procs=channel_workers, scar_workers=scar_workers) as g:
        g.wait_ready()
        names = sorted(n for n in g.cpu_seconds() if not n.startswith("_"))
        # 0.25x: at 0.4x a sharded scar skipped one pair's frame when the suite had a third of 2 cores
        # (two busy loops beside it), a difference of load that the test is not about
        rp = g.replay(bag, rate=0.25)
        got = g.collect(rp, keep=True)
        rp.wait(10)
        log = g.log_text()
    return {(r.link, r.stamp_ns): r.state for r in got}, names, log


def test_the_sharded_graph_delivers_exactly_what_the_unsharded_one_does(lidar_bag):
    one, names1, _ = run(lidar_bag, 1, 1)
    many, names2, log = run(lidar_bag, 2, 3)
    assert names1 == ["channel", "scar"], names1
    assert names2 == ["channel_0", "channel_1", "channel_2", "scar_0", "scar_1"], names2
    expected = 18 * int(SECONDS * 10)
    assert len(one) == expected and set(many) == set(one), (len(one), len(many), log[-2000:])
    for key, a in one.items():
        b = many[key]
        assert np.array_equal(a.delay_s, b.delay_s) and np.array_equal(a.gain, b.gain), key
        assert np.array_equal(a.doppler_hz, b.doppler_hz) and np.array_equal(a.kind, b.kind), key
        assert a.summary == b.summary or all(
            (np.isnan(a.summary[k]) and np.isnan(b.summary[k])) or a.summary[k] == b.summary[k] for k in a.summary), key
