"""The replay node reads a frame's messages before the frame is due and publishes them back to back
(nodes/replay.py play_pass), on a fake clock: no timing, so nothing here depends on the machine's load.

Issue 13: the replay read (decompressed, decoded) each message right after publishing the one before,
so a frame's six scans left over ~2.5 ms of reads (scar waited for the last) and the next frame's first
read fell in the middle of the pipeline's work on this one."""
from collections import deque

from msgs import examples
from nodes.replay import ReadAhead, play_pass, read_lead

PERIOD = 100_000_000


class Clock:
    """A fake monotonic clock; every read of the bag advances it by `read_s`."""

    def __init__(self, read_s=0.003):
        self.t, self.read_s, self.log = 0.0, read_s, []

    def __call__(self):
        return self.t

    def wait_until(self, t):
        self.t = max(self.t, t)

    def source(self, frames=5, vehicles=("Car1", "Car2", "Car3"), gap_ns=0):
        """A bag's messages: each frame's scans at the same publish time (gap_ns apart if given)."""
        for f in range(frames):
            for k, v in enumerate(vehicles):
                self.t += self.read_s   # reading (decompressing, decoding) takes time
                pub = f * PERIOD + k * gap_ns
                self.log.append(("read", v, f, self.t))
                yield pub, f"/{v}/lidar", examples.lidar_scan(v, seq=f, n_points=10, stamp_ns=f * PERIOD)

    def publish(self, topic, msg):
        self.log.append(("pub", msg.vehicle, msg.header.seq, self.t))


def test_read_ahead_batches_what_is_due_together_and_reads_the_next_head():
    src = iter([(0, "a", 1), (0, "b", 2), (5, "c", 3), (100, "d", 4), (300, "e", 5)])
    ra = ReadAhead(src)
    assert ra.head == (0, "a", 1)
    assert ra.batch(0) == [(0, "a", 1), (0, "b", 2)] and ra.head == (5, "c", 3)
    assert ra.batch(200) == [(5, "c", 3), (100, "d", 4)] and ra.head == (300, "e", 5)
    assert ra.batch(0) == [(300, "e", 5)] and ra.head is None and ra.batch(0) == []


def test_lead_is_twice_the_slowest_recent_read_plus_10_ms_unless_given_and_capped():
    assert read_lead([]) == 0.5                 # nothing read yet: at once (capped)
    assert abs(read_lead([0.002, 0.005, 0.001]) - 0.020) < 1e-12
    assert read_lead([0.5], lead_ms=7.0) == 0.007
    assert read_lead([0.4]) == 0.5 and read_lead([], lead_ms=1e6) == 0.5   # never more than 0.5 s ahead


def test_a_frames_scans_are_read_before_it_is_due_and_leave_back_to_back():
    clock = Clock(read_s=0.003)
    span = play_pass(clock.source(frames=5), clock.publish, clock.wait_until, clock, wall0=1.0, rate=1.0)
    assert span.count == 15
    pubs = [e for e in clock.log if e[0] == "pub"]
    assert [(v, f) for _, v, f, _ in pubs] == [(v, f) for f in range(5) for v in ("Car1", "Car2", "Car3")]
    for _, v, f, t in pubs:   # on time: the reads did not delay any publication
        assert abs(t - (1.0 + f * 0.1)) < 1e-9, (v, f, t)
    # every read of frame f happened before frame f was due, none between two publications of a frame
    for kind, v, f, t in clock.log:
        if kind == "read":
            assert t <= 1.0 + f * 0.1 + 1e-9, (v, f, t)
    for f in range(5):
        idx = [i for i, e in enumerate(clock.log) if e[0] == "pub" and e[2] == f]
        assert idx == list(range(idx[0], idx[0] + 3)), clock.log
    # and late: the reads of frame f (after the first) start no earlier than its lead before it is due:
    # 2 x the slowest batch read + 10 ms = 34 ms (the first batch's 12 ms: the opening read and three more)
    for kind, v, f, t in clock.log:
        if kind == "read" and f >= 2 and v == "Car2":
            assert t >= 1.0 + f * 0.1 - 0.034 - 1e-9, (v, f, t)


def test_staggered_messages_keep_their_own_times_and_the_duration_cuts_the_span():
    clock = Clock(read_s=0.001)
    reads = deque(maxlen=10)
    span = play_pass(clock.source(frames=6, gap_ns=4_000_000), clock.publish, clock.wait_until, clock,
                     wall0=1.0, rate=2.0, duration_s=0.3, reads=reads)
    pubs = [e for e in clock.log if e[0] == "pub"]
    assert [f for _, _, f, _ in pubs] == [0] * 3 + [1] * 3 + [2] * 3   # 0.3 s of the bag: frames 0-2
    for k, (_, v, f, t) in enumerate(pubs):   # at rate 2, each at half its own time into the bag
        assert abs(t - 1.0 - (f * 0.1 + (k % 3) * 0.004) / 2.0) < 1e-9, (v, f, t)
    assert span.count == 9 and len(reads) > 0


def test_rate_0_publishes_everything_at_once_in_order():
    clock = Clock(read_s=0.0)
    waits = []
    span = play_pass(clock.source(frames=3), clock.publish, waits.append, clock, wall0=0.0, rate=0.0)
    assert span.count == 9 and not waits
    assert [(v, f) for k, v, f, _ in clock.log if k == "pub"] == [(v, f) for f in range(3) for v in ("Car1", "Car2", "Car3")]


def test_a_fast_replay_keeps_time_and_its_batches_stay_one_frame():
    """At rate 4 a frame of six 3 ms reads (18 ms) fits its 25 ms period. Found in review: with the batch
    window grown with the lead, one long read made the next batch bigger, its read longer and the lead
    longer again, until batches of 35 frames were read at once and published up to 0.6 s late."""
    vehicles = tuple(f"Car{k}" for k in range(1, 7))
    clock = Clock(read_s=0.003)
    sizes = []
    real_batch = ReadAhead.batch

    def spy(self, window_ns):
        out = real_batch(self, window_ns)
        sizes.append(len(out))
        return out

    ReadAhead.batch = spy
    try:
        play_pass(clock.source(frames=120, vehicles=vehicles), clock.publish, clock.wait_until, clock,
                  wall0=1.0, rate=4.0)
    finally:
        ReadAhead.batch = real_batch
    late = [t - (1.0 + f * 0.1 / 4.0) for kind, _, f, t in clock.log if kind == "pub"]
    assert len(late) == 720 and max(sizes) == 6
    assert max(late) < 0.005, max(late)   # on time, give or take a read


def test_each_loop_pass_is_opened_ahead_by_its_own_opening_time_so_its_first_frame_is_on_time():
    """A probe (21st session): with --loop --start each pass's first message left 8-57 ms late. A pass's
    opening (seek, then the bag's first half second read to find where --start counts from) takes far longer
    than a batch's read, and the next pass was opened only the batches' lead (2 x 1 ms + 10 ms) ahead."""
    clock = Clock(read_s=0.001)
    open_s = 0.040

    def opened_source():
        clock.t += open_s          # opening the bag and seeking: before the first message comes
        yield from clock.source(frames=15)    # more batches than the reads kept: the opening is forgotten

    reads, opens, wall0 = deque(maxlen=10), deque(maxlen=10), 1.0
    for k in range(3):            # three passes of a loop, each 1.5 s long
        span = play_pass(opened_source(), clock.publish, clock.wait_until, clock, wall0=wall0, rate=1.0,
                         reads=reads, opens=opens)
        wall0 += span.pub_length_ns / 1e9
    pubs = [e for e in clock.log if e[0] == "pub"]
    assert len(pubs) == 135
    due = [1.0 + p * 1.5 + f * 0.1 for p in range(3) for f in range(15) for _ in range(3)]
    late = [t - d for (_, _, _, t), d in zip(pubs, due)]
    assert max(late) < 1e-9, [round(x * 1e3, 1) for x in late]   # every pass's first frame too
    assert list(opens) and min(opens) >= open_s


def test_a_gap_in_the_bag_is_said_as_it_is_played():
    """A restart probe (23rd session): a bag with a 20 s hole played through it in silence."""
    clock = Clock(read_s=0.001)
    frames = [(f * PERIOD + (20_000_000_000 if f >= 3 else 0), "/Car1/lidar",
               examples.lidar_scan("Car1", seq=f, n_points=10, stamp_ns=f * PERIOD)) for f in range(6)]
    said = []
    span = play_pass(iter(frames), clock.publish, clock.wait_until, clock, wall0=0.0, rate=1.0, say=said.append)
    assert span.count == 6 and len(said) == 1, said
    assert "no message for 20.1 s from 0.2 s into this pass" in said[0], said
