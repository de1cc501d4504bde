"""scar pairs the scans of a frame whose stamps are within sync_tolerance_ms (a client review, 31st session).

Published as docs/streaming.md's "Publishing from your own process" then said (each sensor stamping its own
sweep), two vehicles 7 ms apart never formed a frame: 0 ChannelStates, and only `unlinked_frames` counting up.
"""
import logging

from msgs import examples
from nodes.scar import UNPAIRED_TELL, FrameAssembler, tell_unpaired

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


def test_scans_farther_apart_than_the_tolerance_are_said_once(caplog):
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.05, sync_tolerance_s=0.0)   # equal stamps only
    told, half = False, UNPAIRED_TELL // 2
    with caplog.at_level(logging.WARNING, logger="scar"):
        for seq in range(1, half + 2):
            asm.add(_scan("Car1", seq), now=seq)
            asm.add(_scan("Car2", seq, 7.0), now=seq)
            assert asm.ready(seq + 0.1) is None   # two frames of one vehicle each, dropped
            told = tell_unpaired(asm, told)
            assert told == (2 * seq >= UNPAIRED_TELL)
        assert tell_unpaired(asm, told)
    lines = [r.getMessage() for r in caplog.records if "holding one vehicle's scan alone" in r.getMessage()]
    assert len(lines) == 1 and f"Car1 {half}, Car2 {half}" in lines[0] and "sync_tolerance_ms = 0" in lines[0]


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


def test_a_sensor_started_before_the_others_or_a_lone_late_frame_is_not_told():
    """The first live check of the rule above: Car1 started 0.4 s before Car2, and stopped before it, and over
    the run the frames alone at either end added up to the tell. Only a run of them while the others are heard,
    not broken by a frame that forms a link, counts."""
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.05)
    told = False
    for seq in range(1, 40):                    # Car1 alone, Car2 not heard yet: not counted
        asm.add(_scan("Car1", seq), now=seq * 0.1)
        asm.ready(seq * 0.1 + 0.06)
        told = tell_unpaired(asm, told)
    assert not told and not asm.unlinked_alone and asm.unlinked == 39
    for seq in range(40, 200):                  # every 8th frame Car2's scan is lost: a lone frame, then links
        asm.add(_scan("Car1", seq), now=seq * 0.1)
        if seq % 8:
            asm.add(_scan("Car2", seq), now=seq * 0.1)
        asm.ready(seq * 0.1 + 0.06)
        told = tell_unpaired(asm, told)
    assert not told and asm.unlinked > 39
