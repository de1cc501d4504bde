"""runtime.bench.backlog, the replay test's keep-up check: flat on a graph that keeps up (slow or fast),
climbing on one that falls behind the stream."""
import numpy as np

from runtime.bench import backlog

PERIOD_NS = 100_000_000


def series(frames, work_ms, links=18, jitter_ms=30.0, seed=0):
    """(stamps, latencies) of a graph that needs work_ms per frame, frames every 100 ms, one queue."""
    rng = np.random.default_rng(seed)
    stamps, lats, free_at = [], [], 0.0
    for k in range(frames):
        t = k * 100.0
        start = max(t, free_at)
        free_at = start + work_ms + rng.exponential(jitter_ms / 3)
        for _ in range(links):
            stamps.append(k * PERIOD_NS)
            lats.append(free_at - t + rng.uniform(0, jitter_ms))
    return stamps, lats


def test_a_graph_that_keeps_up_is_flat_however_slow():
    for work in (20.0, 85.0):   # a fast machine and a slow one; both keep up with 10 Hz
        b = backlog(*series(120, work, seed=int(work)))
        assert b["frames"] == 115
        assert abs(b["slope_ms_per_s"]) < 5 and abs(b["rise_ms"]) < 25, (work, b)


def test_a_graph_that_falls_behind_climbs():
    b = backlog(*series(120, 105.0))   # 5 % too slow for the stream
    assert b["slope_ms_per_s"] > 30 and b["rise_ms"] > 200, b


def test_the_slowest_state_of_a_frame_counts_and_warm_up_is_left_out():
    stamps = [k * PERIOD_NS for k in range(20) for _ in range(2)]
    lats = [v for k in range(20) for v in (10.0, 40.0 + 10 * k)]   # one link of each frame climbs
    lats[1] = 5000.0   # the first frame's warm-up
    b = backlog(stamps, lats, settle_s=0.5)
    assert b["frames"] == 15
    assert abs(b["slope_ms_per_s"] - 100.0) < 1e-6


def test_too_few_frames_give_nan_not_a_verdict():
    b = backlog([0, PERIOD_NS], [10.0, 10.0], settle_s=0.0)
    assert b["frames"] == 2 and np.isnan(b["slope_ms_per_s"])
