"""Re-review (iter_bag reorder): runtime.bag.iter_bag promises "the BagMessages in publish_time order". The new
second release rule (a message leaves the heap once it has waited the reorder window in *log* time) breaks that
for an ordinary two-host recording where one sender's clock runs 2 s ahead of the recorder's: its messages are
released 0.5 s after they were logged whenever no synced message is waiting (the synced vehicle started later, or
dropped out for more than 0.5 s), ~1.5 s before the synced sender's messages that were published earlier.
`bag play` then waits for the ahead message's publish time and publishes the other vehicle's scans in late bursts.
Before the change the heap held ~2.5 s of messages and the order was exact."""
import pytest

import msgs
from msgs import examples
from runtime.bag import BagWriter, iter_bag

pytestmark = pytest.mark.timeout(30)


def _bag(path, ahead_ns=2_000_000_000, frames=60):
    t0 = 10**18
    rows = []
    for seq in range(frames):
        log_t = t0 + seq * 100_000_000
        if seq >= 20:   # the recorder-synced sender starts 2 s after the other (or comes back from a 2 s drop)
            rows.append((log_t, "/Car1/lidar", "Car1", log_t, seq))
        rows.append((log_t + 1, "/Car2/lidar", "Car2", log_t + ahead_ns, seq))  # its host's clock 2 s ahead
    with BagWriter(path, compression="none") as w:
        for log_t, topic, v, pub, seq in sorted(rows):
            m = examples.lidar_scan(v, seq=seq, n_points=10, stamp_ns=pub)
            w.write(topic, "LidarScan", msgs.encode(m), log_t, pub, seq)
    return path


def test_iter_bag_keeps_publish_order_when_one_senders_clock_is_two_seconds_ahead(tmp_path):
    p = _bag(tmp_path / "two_hosts.mcap")
    pubs = [m.publish_time_ns for m in iter_bag(p)]
    assert len(pubs) == 100
    late, top = [], pubs[0]
    for p_ns in pubs:
        if p_ns < top:
            late.append((top - p_ns) / 1e9)
        top = max(top, p_ns)
    assert not late, (f"{len(late)} messages come out after one published up to {max(late):.1f} s later "
                      "(bag play publishes them in a burst once that one is due)")
