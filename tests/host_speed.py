"""How fast this host is, for the tests that run the live graph against the clock.

The project's 2-core machine has been seen at 37-49 float32 GEMM GFLOP/s on one day and 107-203 on others, for
the same code: the 18-link graph costs 43 ms of CPU a frame on the fast host and 167 ms on the slow one, of the
200 ms that two cores give per 100 ms frame. On the slow host a 1x replay loses frames however correct the graph
is. So a test that checks delivery and backlog (what the graph does) replays at a rate this host can carry, and
`somv2v bench` keeps measuring at 1x (how fast it does it). On a host at REFERENCE_GFLOPS or faster the rate is 1x,
as it always was; the probe measures the machine (runtime/bench_floor.machine_peak), never the code under test,
so a slower graph still fails these tests.
"""
from __future__ import annotations

import functools

# the slowest host on which the 18-link replay test has kept up at 1x with room to spare (CI of the twenty-third
# session: 173 GFLOP/s; the eighteenth session's 135 GFLOP/s host kept up with p99 58 ms)
REFERENCE_GFLOPS = 150.0
SLOWEST_RATE = 0.25


@functools.lru_cache(maxsize=1)
def host_gflops() -> float:
    from runtime.bench_floor import machine_peak
    return machine_peak()["gflops"]


def replay_rate() -> float:
    """1.0 on a host at least as fast as the reference, else its share of the reference (at least 0.25)."""
    return min(1.0, max(SLOWEST_RATE, host_gflops() / REFERENCE_GFLOPS))


def is_slow() -> bool:
    return host_gflops() < REFERENCE_GFLOPS
