"""The replay test: 12 s of the six link vehicles' LiDAR, replayed at 1x through the full graph of separate
processes (replay -> scar -> 2 x channel -> this test's subscriber). Every ChannelState of the 18 links must
arrive, once, and the graph must keep up with the stream: the latency of a frame may not grow over the
replay (``runtime.bench.backlog``). The nodes conflate (a link that falls behind skips to its newest map),
so a graph too slow for 10 Hz shows as lost states or as a latency that climbs frame by frame.

On a host slower than tests/host_speed.REFERENCE_GFLOPS the replay runs at that host's share of 1x (at least
0.25x): two cores at 41 GFLOP/s spend 167 ms of CPU on a frame, so 1x loses frames there whatever the code does.

The latency itself (p50 / p99 / max, measured against the earliest publication of the two source scans) is
printed, not bounded here: how long a frame takes is the machine's speed as much as the graph's. On the
project's 2-core machine it was 35-60 ms at p50 in one session and 80-90 ms in another, for the same code
(float32 GEMM 270 against 106 GFLOP/s). ``somv2v bench`` measures it stage by stage; issue 13 holds the
goals.
"""
import pytest

from runtime.bench import backlog, percentiles
from runtime.client import all_link_names
from runtime.graph import GraphRun
from tests.host_speed import host_gflops, replay_rate

MAX_SLOPE_MS_PER_S = 10.0   # latency growth a graph that keeps up never shows (see the test)
MAX_RISE_MS = 50.0
SECONDS = 12.0

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def lidar_bag(tmp_path_factory):
    from nodes.lidar_sim import simulate_to_bag
    path = tmp_path_factory.mktemp("replay") / "crossroad_12s.mcap"
    n = simulate_to_bag(path, seconds=SECONDS, vtd="high")
    assert n == 6 * int(SECONDS * 10)
    return path


@pytest.fixture(scope="module")
def model():
    from nodes.scar_model import SHIPPED
    assert SHIPPED.is_file(), f"the shipped ScaR model {SHIPPED} is missing"
    return None  # None = the shipped model, as the default launch runs it


def test_18_links_at_1x_none_lost_and_no_backlog(lidar_bag, model):
    """At 1x where the host has the reference's speed; on a slower host at the rate it can carry."""
    from runtime.bag import bag_info, read_bag
    info = bag_info(lidar_bag)
    assert info["duration_s"] >= 10 - 0.1 - 1e-9 and len(info["topics"]) == 6
    links = all_link_names()
    assert len(links) == 18
    stamps = sorted({m.publish_time_ns for m in read_bag(lidar_bag)})
    rate = replay_rate()
    print(f"host: {host_gflops():.0f} GFLOP/s float32 GEMM; replay at rate {rate:.2f}")
    with GraphRun(links, model=model, channel_procs=2) as g:
        g.wait_ready()
        rp = g.replay(lidar_bag, rate=rate)
        received = g.collect(rp)
        rp.wait(10)
        log = g.log_text()
    got = {}
    for r in received:
        got.setdefault((r.link, r.stamp_ns), []).append(r)
    expected = {(l, s) for l in links for s in stamps}
    lost = expected - set(got)
    dups = [k for k, v in got.items() if len(v) > 1]
    lat = percentiles([r.latency_ms for r in received])
    report = (f"rate {rate:.2f} ({host_gflops():.0f} GFLOP/s host): {len(received)}/{len(expected)} ChannelStates, {len(lost)} lost, {len(dups)} duplicated; "
              f"end-to-end p50 {lat['p50']:.1f} p90 {lat['p90']:.1f} p99 {lat['p99']:.1f} max {lat['max']:.1f} ms")
    print(report)
    worst = sorted(received, key=lambda r: -r.latency_ms)[:8]
    t0 = min(stamps)
    print("slowest:", ", ".join(f"{r.latency_ms:.0f} ms at {(r.stamp_ns - t0) / 1e9:.1f} s" for r in worst))
    assert not lost, report + "\n" + log[-3000:]
    assert not dups and set(got) == expected, report
    # each link's ChannelStates are numbered by their topic, 0, 1, 2, ... (msgs/README.md), not by the scans
    for l in links:
        seqs = [r.seq for r in sorted((r for r in received if r.link == l), key=lambda r: r.stamp_ns)]
        assert seqs == list(range(len(stamps))), (l, seqs[:12])
    # The graph keeps up: after the warm-up (the first 0.5 s: first ONNX Runtime run, first clustering),
    # a frame's slowest state is not later at the end of the replay than at its start. Noise on a shared
    # 2-core machine moves the slope by ~1 ms/s and the rise by ~10 ms; a graph 10 % too slow for the
    # stream adds 100 ms/s (and drops frames, which "none lost" catches first).
    b = backlog([r.stamp_ns for r in received], [r.latency_ms for r in received], settle_s=0.5)
    print(f"backlog: {b['frames']} frames, latency slope {b['slope_ms_per_s']:.1f} ms/s, "
          f"rise {b['rise_ms']:.1f} ms (first to last third)")
    assert b["frames"] >= 100, b
    assert b["slope_ms_per_s"] < MAX_SLOPE_MS_PER_S and b["rise_ms"] < MAX_RISE_MS, report + f"; {b}"
