"""Review (sensor timing): a link between two 20 Hz LiDARs beside a 10 Hz vehicle gets 10 Hz, silently.

docs/streaming.md: "a frame is processed when all its vehicles have arrived or frame_timeout_ms after the first".
With Car1 and Car2 at 20 Hz and Car3 at 10 Hz (links Car1-Car2, Car1-Car3, Car2-Car3), every frame at x.x50 s holds
Car1 + Car2 (a complete Car1-Car2 link) and waits for Car3 (frame_timeout_ms 60 > the 50 ms period). Before it
times out the next frame (Car1 + Car2 + Car3) is complete, and FrameAssembler.ready() discards every older frame:
the Car1-Car2 frame is neither processed nor counted (late 0, unlinked_frames 0, dropped 0). Live (master + scar +
channel + an own pyzmq publisher, 10 s): 200 scans of Car1 and of Car2 received, 100 Car1-Car2 ChannelStates.
"""
from msgs import examples
from nodes.scar import FrameAssembler
from somv2v.input_guard import StampGuard

MS = 1_000_000
LINKS = [("Car1-Car2", "Car1", "Car2"), ("Car1-Car3", "Car1", "Car3"), ("Car2-Car3", "Car2", "Car3")]


def _drive(rates_hz, seconds=5.0, latency_s=0.005):
    now = [0.0]
    asm = FrameAssembler(["Car1", "Car2", "Car3"], timeout_s=0.06,
                         guard=StampGuard(clock=lambda: now[0], wall_ns=lambda: int(now[0] * 1e9)), links=LINKS)
    events = []
    for v, hz in rates_hz.items():
        period_ms = round(1000 / hz)
        for k in range(int(seconds * hz)):
            stamp_ms = 1000 + k * period_ms
            events.append((stamp_ms / 1e3 + latency_s, v, stamp_ms))
    events.sort()
    frames, i = [], 0
    for step in range(int((seconds + 1.5) * 1000)):      # the node's loop, on a 1 ms clock
        now[0] = step / 1000
        while i < len(events) and events[i][0] <= now[0]:
            _, v, stamp_ms = events[i]
            asm.add(examples.lidar_scan(v, seq=i, n_points=10, stamp_ns=stamp_ms * MS), now[0])
            i += 1
        while (f := asm.ready(now[0])) is not None:
            frames.append(f)
    return asm, frames


def test_a_link_of_two_20hz_sensors_keeps_its_rate_beside_a_10hz_vehicle():
    asm, frames = _drive({"Car1": 20, "Car2": 20, "Car3": 10})
    car12 = sum(1 for _, scans in frames if "Car1" in scans and "Car2" in scans)
    # 100 sweeps each of Car1 and Car2, all in step (equal stamps), none lost on the way
    assert car12 >= 90, (f"Car1-Car2 got {car12} of 100 frames (late {asm.late}, unlinked {asm.unlinked}, "
                         f"stale {asm.stale}): its x.x50 s frames were discarded by the next complete frame")


def test_with_equal_rates_every_frame_is_processed():   # the control: passes now
    asm, frames = _drive({"Car1": 20, "Car2": 20, "Car3": 20})
    assert sum(1 for _, scans in frames if "Car1" in scans and "Car2" in scans) == 100
