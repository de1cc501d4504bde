"""Review (sensor timing): a vehicle whose scans arrive more than frame_timeout_ms (60) after the others' never gets
a map, with no log line (3 vehicles) or one that names the wrong cause (2 vehicles).

The stamps are equal (one clock, in step, as docs/streaming.md "Publishing from your own process" asks); only the
delivery differs (a remote vehicle's LiDAR over a 75 ms radio or network hop). The frame of the early vehicles
times out without it; then its scan is dropped as `late` (3 vehicles: its links get nothing, and scar says nothing:
no `tell_unpaired`, not absent, only the `late` counter), or it opens a frame of its own that times out alone
(2 vehicles: scar warns that "no other vehicle's scan was stamped within sync_tolerance_ms", advice to fix the
clocks, which are right; frame_timeout_ms is the knob). Live (own pyzmq publisher, 10 s, Car3 sent 75 ms after
its stamp): Car1-Car3 and Car2-Car3 0 ChannelStates, scar's log silent, `late 100`; with two vehicles 0
ChannelStates, `unlinked_frames 199` and the clock warning.
"""
import logging

from msgs import examples
from nodes.scar import FrameAssembler, ScanGate, tell_unpaired
from somv2v.input_guard import StampGuard

MS = 1_000_000


def _drive(vehicles, links, delay_s, seconds=6.0):
    now = [0.0]
    asm = FrameAssembler(vehicles, timeout_s=0.06, guard=StampGuard(clock=lambda: now[0], wall_ns=lambda: int(now[0] * 1e9)),
                         links=links)
    gate = ScanGate(asm, {})
    events = sorted((1.0 + k / 10 + 0.005 + delay_s.get(v, 0.0), v, (1000 + k * 100) * MS)
                    for v in vehicles for k in range(int(seconds * 10)))
    frames, i, told = [], 0, False
    for step in range(int((seconds + 1.5) * 1000)):
        now[0] = step / 1000
        while i < len(events) and events[i][0] <= now[0]:
            _, v, stamp = events[i]
            gate.offer(f"/{v}/lidar", examples.lidar_scan(v, seq=i, n_points=10, stamp_ns=stamp), now[0])
            i += 1
        while (f := asm.ready(now[0])) is not None:
            frames.append(f)
        told = tell_unpaired(asm, told, now[0])
    return asm, frames


def _warnings(caplog):
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING and r.name == "scar"]


def test_a_vehicle_delivered_75_ms_late_gets_its_links_or_is_told_of(caplog):
    links = [("Car1-Car2", "Car1", "Car2"), ("Car1-Car3", "Car1", "Car3"), ("Car2-Car3", "Car2", "Car3")]
    with caplog.at_level(logging.INFO, logger="scar"):
        asm, frames = _drive(["Car1", "Car2", "Car3"], links, {"Car3": 0.075})
    with_car3 = sum(1 for _, scans in frames if "Car3" in scans)
    told = [m for m in _warnings(caplog) if "Car3" in m]
    assert with_car3 > 0 or told, (f"Car3's links got 0 of 60 frames (late {asm.late}) and scar logged nothing "
                                   f"about Car3: {_warnings(caplog)}")


def test_two_vehicles_75_ms_apart_on_delivery_pair_or_are_told_the_real_cause(caplog):
    links = [("Car1-Car2", "Car1", "Car2"), ("Car2-Car1", "Car2", "Car1")]
    with caplog.at_level(logging.INFO, logger="scar"):
        asm, frames = _drive(["Car1", "Car2"], links, {"Car2": 0.075})
    paired = sum(1 for _, scans in frames if len(scans) == 2)
    lines = _warnings(caplog)
    # the stamps are equal: a warning that they are not within sync_tolerance_ms sends the user to the wrong fix
    right = lines and all("stamped within sync_tolerance_ms" not in m for m in lines) and any(
        "frame_timeout_ms" in m for m in lines)
    assert paired > 0 or right, f"0 of 60 frames paired (unlinked {asm.unlinked}); scar said: {lines}"
