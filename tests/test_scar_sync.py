"""scar pairs the scans of a frame whose stamps are within sync_tolerance_ms (a client review, 31st session).

Published as docs/streaming.md's "Publishing from your own process" then said (each sensor stamping its own
sweep), two vehicles 7 ms apart never formed a frame: 0 ChannelStates, and only `unlinked_frames` counting up.
"""
import logging

from msgs import examples
from nodes.scar import FrameAssembler, tell_unpaired

MS = 1_000_000


def _scan(vehicle, seq, offset_ms=0.0):
    return examples.lidar_scan(vehicle, seq=seq, stamp_ns=seq * 100 * MS + int(offset_ms * MS))


def test_scans_a_few_ms_apart_form_one_frame_keyed_by_the_earliest():
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.05)
    for seq in range(1, 6):
        asm.add(_scan("Car2", seq, 7.0), now=seq)          # the later stamp arrives first
        asm.add(_scan("Car1", seq), now=seq)
        stamp, scans = asm.ready(seq)
        assert stamp == seq * 100 * MS and set(scans) == {"Car1", "Car2"}
    assert asm.unlinked == 0 and asm.late == 0


def test_equal_stamps_and_frames_a_period_apart_are_as_before():
    asm = FrameAssembler(["Car1", "Car2", "Car3"], timeout_s=0.05)
    asm.add(_scan("Car1", 1), now=0.0)
    asm.add(_scan("Car1", 2), now=0.0)        # the next frame of the same vehicle: not merged
    asm.add(_scan("Car2", 1), now=0.0)
    asm.add(_scan("Car2", 2, 24.0), now=0.0)  # within the tolerance of frame 2, not of frame 1
    assert sorted(asm.frames) == [100 * MS, 200 * MS]
    assert set(asm.frames[200 * MS]) == {"Car1", "Car2"}
    # a vehicle's second scan within the tolerance of a frame it is in starts a frame of its own
    asm.add(_scan("Car3", 1), now=0.0)
    asm.add(examples.lidar_scan("Car3", seq=5, stamp_ns=100 * MS + 10 * MS), now=0.0)
    assert set(asm.frames[100 * MS]) == {"Car1", "Car2", "Car3"} and 110 * MS in asm.frames


def test_a_straggler_within_the_tolerance_of_a_done_frame_is_late():
    asm = FrameAssembler(["Car1", "Car2", "Car3"], timeout_s=0.05)
    asm.add(_scan("Car1", 1), now=0.0)
    asm.add(_scan("Car2", 1, 3.0), now=0.0)
    assert asm.ready(0.06)[0] == 100 * MS        # timed out without Car3
    asm.add(_scan("Car3", 1, 12.0), now=0.07)     # its scan of that frame, too late
    assert asm.late == 1 and not asm.frames


def _run(asm, frames, told=False, period=0.1):
    """Feed [(seq, {vehicle: offset ms})] at 10 Hz of clock; returns whether scar told of unpaired frames."""
    for seq, who in frames:
        now = seq * period
        for v, off in who.items():
            asm.add(_scan(v, seq, off), now=now)
        asm.ready(now + 0.06)
        asm.ready(now + 0.07)
        told = tell_unpaired(asm, told, now + 0.07)
    return told


def test_scans_farther_apart_than_the_tolerance_are_said_once(caplog):
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.05, sync_tolerance_s=0.0)   # equal stamps only
    with caplog.at_level(logging.WARNING, logger="scar"):
        assert not _run(asm, [(seq, {"Car1": 0.0, "Car2": 7.0}) for seq in range(1, 15)])   # 1.4 s: not yet
        assert _run(asm, [(seq, {"Car1": 0.0, "Car2": 7.0}) for seq in range(15, 40)])
        assert tell_unpaired(asm, True, 10.0)
    lines = [r.getMessage() for r in caplog.records if "holding that vehicle's scan alone" in r.getMessage()]
    assert len(lines) == 1 and "Car1 (" in lines[0] and "Car2 (" in lines[0] and "sync_tolerance_ms = 0" in lines[0]


def test_a_third_vehicle_off_the_others_clock_is_told():
    """The re-read of the change: Car1 and Car2 on one clock, Car3 50 ms off: Car3 got no map for 199 frames,
    and each Car1-Car2 frame ended the run that would have told of it."""
    asm = FrameAssembler(["Car1", "Car2", "Car3"], timeout_s=0.05)
    assert _run(asm, [(seq, {"Car1": 0.0, "Car2": 0.0, "Car3": 50.0}) for seq in range(1, 40)])
    assert set(asm.alone_run) == {"Car3"}


def test_a_sensor_that_stops_or_starts_before_the_others_is_not_told():
    """A sensor that stopped left its partner alone (20 Hz: 18 frames in its last second heard, over the first
    rule's count), and one started before the others; neither is a clock problem."""
    for rate in (10, 20):
        asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.04)
        p = 1.0 / rate
        frames = [(seq, {"Car1": 0.0}) for seq in range(1, 30)]                      # Car2 not started
        frames += [(seq, {"Car1": 0.0, "Car2": 3.0}) for seq in range(30, 80)]      # both
        frames += [(seq, {"Car1": 0.0}) for seq in range(80, 200)]                   # Car2 stopped
        assert not _run(asm, frames, period=p), rate
    # every 8th scan of Car2 lost: lone frames, each run ended by the next frame that forms the link
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.05)
    assert not _run(asm, [(seq, {"Car1": 0.0, **({"Car2": 0.0} if seq % 8 else {})}) for seq in range(1, 200)])
    assert asm.unlinked > 20


def test_sensors_faster_than_twice_the_tolerance_lose_no_frame():
    """The re-read of the change: at 40 Hz (frames 25 ms apart) every other frame was dropped as late, since a
    new frame's scans fell within the tolerance after the frame just done."""
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.02)
    done = 0
    for k in range(1, 41):
        stamp = k * 25 * MS
        for v in ("Car1", "Car2"):
            asm.add(examples.lidar_scan(v, seq=k, stamp_ns=stamp), now=k * 0.025)
        done += asm.ready(k * 0.025) is not None
    assert done == 40 and asm.late == 0


def test_a_frame_never_spans_more_than_the_tolerance_whatever_the_arrival_order():
    import itertools
    offsets = {"Car1": 0.0, "Car2": 20.0, "Car3": 40.0}
    for order in itertools.permutations(offsets):
        asm = FrameAssembler(list(offsets), timeout_s=0.05)
        for v in order:
            asm.add(_scan(v, 1, offsets[v]), now=0.0)
        for members in asm.frames.values():
            stamps = [m.header.stamp_ns for m in members.values()]
            assert max(stamps) - min(stamps) <= 25 * MS, (order, asm.frames)
            assert min(stamps) in asm.frames and asm.frames[min(stamps)] is members   # keyed by the earliest


def test_a_sensor_far_from_the_origin_is_said_once(caplog):
    """ScaR's extra layers are float32 world geometry: far from the origin they change (a channel review, 31st
    session); scar says so once, and goes on."""
    import numpy as np

    from nodes.scar import ScanGate
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.05)
    gate = ScanGate(asm, {})
    with caplog.at_level(logging.WARNING, logger="scar"):
        for seq in range(1, 4):
            for v in ("Car1", "Car2"):
                s = _scan(v, seq)
                s.pose[:] = np.array([9000.0 + seq, -9000.0, 1.8, 0.0])
                assert gate.offer(f"/{v}/lidar", s, float(seq))
    lines = [r.getMessage() for r in caplog.records if "from the world origin" in r.getMessage()]
    assert len(lines) == 1 and "9.0 km" in lines[0]
