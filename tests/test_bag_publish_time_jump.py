"""Review (bag faults): a bag whose publish times jump ahead of their log times by hours (the publisher's
clock stepped forward an hour mid-recording, or a publisher on a host whose clock is an hour ahead) is read
wholly into memory by runtime.bag.iter_bag before the first message after the jump is yielded: its
reorder heap is drained only once a message's log_time is past the head's publish_time + 0.5 s, which
never happens. docs/streaming.md: "Replay streams the bag chunk by chunk ... memory does not grow with the
bag"; here the peak is the whole bag (15.6 MB for a 14.6 MB bag, against 2.4 MB without the jump), and
`bag play` publishes nothing more until the whole file has been read."""
import time
import tracemalloc

import pytest

import msgs
from msgs import examples
from runtime.bag import BagWriter

pytestmark = pytest.mark.timeout(60)
HOUR_NS = 3600 * 10**9


def _bag(path, jump_at=10, frames=600):
    with BagWriter(path, compression="none") as w:
        for seq in range(frames):
            m = examples.lidar_scan("Car1", seq=seq, n_points=2000)   # ~24 kB a message
            log_t = 10**18 + seq * 100_000_000
            pub = log_t + (HOUR_NS if seq >= jump_at else 0)
            w.write("/Car1/lidar", "LidarScan", msgs.encode(m), log_t, pub, seq)
    return path


def test_replay_of_a_bag_whose_publish_times_jump_an_hour_streams_in_bounded_memory(tmp_path):
    from nodes.replay import messages
    p = _bag(tmp_path / "jump.mcap")
    size = p.stat().st_size
    assert size > 14e6
    tracemalloc.start()
    n, peak_before_jump_msg = 0, None
    for pub_ns, topic, msg in messages(p):
        n += 1
        if n == 11:   # the first message after the jump
            peak_before_jump_msg = tracemalloc.get_traced_memory()[1]
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert n == 600
    # the reorder holds at most runtime.bag.HOLD_MAX_NS (10 s) of the recording: a sixth of this 60 s bag
    assert peak_before_jump_msg < size / 2, (f"{peak_before_jump_msg / 1e6:.1f} MB held before the first message "
                                             f"after the jump, of a {size / 1e6:.1f} MB bag")
    assert peak < size / 2, f"peak {peak / 1e6:.1f} MB for a {size / 1e6:.1f} MB bag"
