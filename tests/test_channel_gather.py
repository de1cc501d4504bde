"""The channel node gathers a frame's maps into one batch (nodes/channel.py gather_frame), with a fake poll.

Issue 13: a worker's nine maps came in several polls (batches of 1-9 links, median 7-8 over a bench
run), and every later part of a frame waited for the parts before it. Twentieth session: the scar node,
preempted while it publishes, left gaps of 2-5 ms between a frame's maps, and a gap of one gather_ms split
the frame (1-6 % of a bench run's states came in a second batch, 4-6 ms late): an expected link is now
waited for through GATHER_SILENCE_POLLS gather_ms of silence."""
import pytest

from msgs import examples
from nodes.channel import GATHER_MAX_POLLS, GATHER_SILENCE_POLLS, ExpectedLinks, gather_frame

LINKS = ["Car1-Car2", "Car2-Car1", "Car1-Car3"]


def _item(link, seq):
    m = examples.scatterer_map(link, seq=seq)
    return (f"/links/{link}/density", m, 0)


def S(k):
    """The stamp (ns) of examples.scatterer_map(seq=k)."""
    return k * 100_000_000


def _all(newest, have):
    return set(LINKS) - have


class Poll:
    def __init__(self, *batches):
        self.batches, self.timeouts = list(batches), []

    def __call__(self, timeout_s):
        self.timeouts.append(timeout_s)
        return self.batches.pop(0) if self.batches else []


class Clock:
    """gather_frame's clock, moved only by the polls: a wall clock made these tests fail on a loaded machine
    (a 2 ms sleep that took 5 ms ended the silence early)."""
    def __init__(self):
        self.t = 1000.0

    def monotonic(self):
        return self.t


def _fake_clock(monkeypatch) -> Clock:
    import nodes.channel
    c = Clock()
    monkeypatch.setattr(nodes.channel, "time", c)   # gather_frame reads only time.monotonic
    return c


@pytest.fixture
def clock(monkeypatch):
    return _fake_clock(monkeypatch)


class Late(Poll):
    """A poll that waits its whole timeout when it brings nothing, as a socket poll does."""
    def __init__(self, clock, *batches):
        super().__init__(*batches)
        self.clock = clock

    def __call__(self, timeout_s):
        got = super().__call__(timeout_s)
        self.clock.t += timeout_s if not got else timeout_s / 2
        return got


def test_the_rest_of_the_frame_is_waited_for_while_it_keeps_coming():
    poll = Poll([_item(LINKS[1], 3)], [_item(LINKS[2], 3)], [_item("Car9-Car8", 3)])
    got = gather_frame([_item(LINKS[0], 3)], poll, _all, 0.002)
    assert [m.link for _, m, _ in got] == LINKS        # complete: the fourth poll result is not taken
    assert poll.timeouts == [0.002, 0.002] and len(poll.batches) == 1


def test_a_gap_in_the_frame_does_not_split_it(clock):
    """The reproduction: the third map comes after two silent polls (the publisher was preempted). Maps keep
    coming before the gap (a link's map twice: 3 ms of arrivals, then 4 ms of silence), so that a silence
    counted from the gather's start, not from the last map, would end it too early."""
    poll = Late(clock, [_item(LINKS[1], 3)], [_item(LINKS[1], 3)], [_item(LINKS[1], 3)], [], [],
                [_item(LINKS[2], 3)])
    got = gather_frame([_item(LINKS[0], 3)], poll, _all, 0.002)
    links = [m.link for _, m, _ in got]
    assert links[-1] == LINKS[2] and set(links) == set(LINKS) and poll.batches == []


def test_a_missing_map_costs_the_silence_and_nothing_is_dropped(clock):
    poll = Late(clock, [_item(LINKS[1], 3)])
    t0 = clock.t
    got = gather_frame([_item(LINKS[0], 3)], poll, _all, 0.002)
    took = clock.t - t0
    assert [m.link for _, m, _ in got] == LINKS[:2]
    assert len(poll.timeouts) == 1 + GATHER_SILENCE_POLLS and took == pytest.approx(0.001 + GATHER_SILENCE_POLLS * 0.002)
    # maps of another frame are kept too (the bank gives a link with two maps each in turn)
    poll = Late(clock, [_item(LINKS[0], 4)])
    got = gather_frame([_item(LINKS[0], 3)], poll, _all, 0.002)
    assert [(m.link, m.header.seq) for _, m, _ in got] == [(LINKS[0], 3), (LINKS[0], 4)]


def test_a_link_that_stopped_coming_is_not_waited_for_after_two_frames():
    expected = ExpectedLinks(LINKS)
    assert expected.missing(S(1), set()) == set(LINKS)
    expected.saw([_item(LINKS[0], 1), _item(LINKS[1], 1)])              # LINKS[2] missing once
    assert expected.missing(S(2), set()) == set(LINKS)
    expected.saw([_item(LINKS[0], 2), _item(LINKS[1], 2)])              # and twice
    assert expected.missing(S(3), set(LINKS[:2])) == set()
    poll = Poll([_item(LINKS[1], 3)])
    got = gather_frame([_item(LINKS[0], 3)], poll, expected.missing, 0.002)
    assert len(got) == 2 and poll.timeouts == [0.002]                   # complete without it: no wait
    expected.saw(got)
    expected.saw([_item(LINKS[2], 4)])                                  # it comes again: waited for again
    assert expected.missing(S(5), set()) == set(LINKS)


def test_the_second_part_of_a_split_frame_does_not_wait_for_the_first_parts_links(clock):
    """Found in review: a frame whose maps came more than the silence apart is two gathers, and the second
    waited the whole silence for the links the first had already brought."""
    expected = ExpectedLinks(LINKS)
    for k in (1, 2):
        expected.saw([_item(x, k) for x in LINKS])
    expected.saw([_item(LINKS[0], 3)])                                  # frame 3, first part
    poll = Late(clock)
    t0 = clock.t
    got = gather_frame([_item(LINKS[1], 3), _item(LINKS[2], 3)], poll, expected.missing, 0.002)
    assert len(got) == 2 and poll.timeouts == [] and clock.t == t0      # no poll: no wait at all
    # and late maps of an older frame alone are not held either
    expected.saw(got)
    expected.saw([_item(x, 4) for x in LINKS])
    assert expected.missing(S(3), {LINKS[0]}) == set()


def test_links_that_come_in_a_later_part_every_frame_are_not_waited_for_in_the_first():
    """Two scar workers out of phase (found in review): the worker's links from the second came 8 ms after the
    first's, every frame, and each first part waited the whole silence for them. After two frames it does not."""
    expected = ExpectedLinks(LINKS)
    waits = []
    for k in range(1, 6):
        waits.append(bool(expected.missing(S(k), set(LINKS[:2]))))
        expected.saw([_item(x, k) for x in LINKS[:2]])                  # first part
        assert expected.missing(S(k), {LINKS[2]}) == set()                 # second part: complete at once
        expected.saw([_item(LINKS[2], k)])
    assert waits == [True, True, False, False, False]


def test_a_split_once_is_waited_for_whole_in_the_next_frame():
    expected = ExpectedLinks(LINKS)
    for k in (1, 2):
        expected.saw([_item(x, k) for x in LINKS])
    expected.saw([_item(LINKS[0], 3)])                                  # frame 3 split by a gap
    expected.saw([_item(LINKS[1], 3), _item(LINKS[2], 3)])
    assert expected.missing(S(4), {LINKS[0]}) == set(LINKS[1:])            # frame 4: the whole frame again


def test_a_rejected_link_is_never_waited_for():
    """Found in review: a map the gate rejects (a link this worker does not serve) made every gather wait."""
    expected = ExpectedLinks(LINKS)
    for k in (1, 2, 3):
        expected.saw([_item(x, k) for x in LINKS] + [_item("Car7-Car8", k)])
    assert expected.missing(S(4), set(LINKS)) == set()


def test_a_jump_back_in_time_starts_the_bookkeeping_afresh():
    expected = ExpectedLinks(LINKS)
    big = 50 * 1_000_000_000
    for k in (1, 2):
        expected.saw([_item_at(x, big + k * 100_000_000) for x in LINKS])
    expected.saw([_item_at(LINKS[0], 100_000_000)])                     # a looped bag: 50 s back
    assert expected.frame == 100_000_000
    assert expected.missing(100_000_000, {LINKS[0]}) == set(LINKS[1:])  # its later part is waited for


def _item_at(link, stamp_ns):
    m = examples.scatterer_map(link, seq=0)
    m.header.stamp_ns = stamp_ns
    return (f"/links/{link}/density", m, 0)


def test_off_or_complete_means_no_wait():
    poll = Poll([_item(LINKS[1], 3)])
    assert len(gather_frame([_item(LINKS[0], 3)], poll, _all, 0.0)) == 1 and poll.timeouts == []
    full = [_item(link, 3) for link in LINKS]
    assert gather_frame(full, poll, _all, 0.002) == full and poll.timeouts == []



def test_a_gather_out_of_range_stops_the_node_with_one_line():
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "runtime.runner", "channel", "gather_ms:=500"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode != 0 and "gather_ms 500.0 should be 0 (off) or between 1 and 100" in r.stderr
    assert "Traceback" not in r.stderr


def test_a_frame_that_never_completes_does_not_hold_the_maps_past_the_deadline(monkeypatch):
    """Found in review: maps of frame after frame, each within gather_ms of the last (a backlog, two scar
    workers out of phase), with one link that never comes, kept the gather going and the maps waiting."""
    seq = iter(range(1, 10_000))
    clock = _fake_clock(monkeypatch)

    def poll(timeout_s):
        clock.t += timeout_s / 2   # the next frame's map comes within the gather window, every time
        return [_item(LINKS[0], next(seq))]

    t0 = clock.t
    got = gather_frame([_item(LINKS[0], 0)], poll, _all, 0.002)
    took = clock.t - t0
    # GATHER_MAX_POLLS x 2 ms (the poll that crosses the deadline ends it), a map each 1 ms of it
    assert GATHER_MAX_POLLS * 0.002 <= took <= (GATHER_MAX_POLLS + 0.5) * 0.002 + 1e-9, took
    assert len(got) == 1 + round(took / 0.001), (took, len(got))
