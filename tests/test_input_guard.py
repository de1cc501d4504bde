"""Time and content at the node boundary (issue 14, findings 1-3): future stamps, restarted sources and hostile
but well-formed content, on scar's FrameAssembler / ScanGate and channel's MapGate as pure objects."""
import math

import numpy as np
import pytest

import msgs
from msgs import examples
from nodes.scar import FrameAssembler, FramePipeline, fake_scans, select_links
from somv2v.input_guard import JUMP, OK, REJECT, STALE, StampGuard, check_channel_state
from tests.master_wait import wait_for_master

S = 1_000_000_000
VEH = ["Car1", "Car2", "Car3"]


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def frame(asm, seq, now, vehicles=VEH, stamp_ns=None):
    for v in vehicles:
        asm.add(examples.lidar_scan(v, seq=seq, n_points=20, stamp_ns=stamp_ns), now)
    return asm.ready(now)


def test_one_future_stamp_does_not_stop_the_frames_that_follow():
    # finding 1: after one scan stamped far ahead, every later scan was dropped (`stamp <= last_done`)
    asm = FrameAssembler(VEH, timeout_s=0.05)
    assert frame(asm, 1, 0.0)[0] == 100_000_000
    hostile = examples.lidar_scan("Car2", seq=2, n_points=20, stamp_ns=10_000 * S)
    asm.add(hostile, 0.01)
    assert asm.ready(1.0) is None  # not a frame, not the new present
    for seq in range(2, 6):
        got = frame(asm, seq, 0.1 * seq)
        assert got is not None and got[0] == seq * 100_000_000 and set(got[1]) == set(VEH)
    assert asm.guard.rejected == 1 and asm.guard.time_jumps == 0


def test_a_restarted_source_is_followed_after_a_jump_back_and_nothing_of_the_new_timeline_is_lost():
    # finding 2: a respawned simulator starts its stamps again from the beginning; scar dropped them all
    clock = FakeClock()
    asm = FrameAssembler(VEH, timeout_s=0.05, guard=StampGuard(clock=clock))
    for seq in range(100, 105):
        clock.t += 0.1
        assert frame(asm, seq, clock.t)[0] == seq * 100_000_000
    clock.t += 0.3  # a quick restart: the old timeline is quiet, but not long enough to be given up (resync_s)
    verdicts = [asm.add(examples.lidar_scan(v, seq=0, n_points=20), clock.t) for v in VEH]
    stamp, scans = asm.ready(clock.t)
    assert stamp == 0 and set(scans) == set(VEH)  # the held first scan was not lost
    # one stale stamp alone proves nothing; the second confirms the jump
    assert [v.action for v in verdicts] == [REJECT, JUMP, OK]
    for seq in range(1, 4):
        clock.t += 0.1
        assert frame(asm, seq, clock.t)[0] == seq * 100_000_000
    assert asm.guard.time_jumps == 1


def test_one_stale_stamp_is_rejected_without_resetting_the_live_stream():
    clock = FakeClock()
    g = StampGuard(clock=clock)
    for i in range(10):
        clock.t += 0.1
        assert g.check("Car1", i * S // 10).action == OK
    assert g.check("Car2", -50 * S).action == REJECT     # a past stamp from elsewhere
    assert g.check("Car1", 10 * S // 10).action == OK    # the live stream goes on and clears it
    assert g.check("Car2", -50 * S + 1).action == REJECT  # not confirmed: the candidate was dropped
    assert g.time_jumps == 0 and g.rejected == 2


def test_stale_stamps_sent_beside_a_live_stream_never_reset_it():
    clock = FakeClock()
    g = StampGuard(clock=clock)
    for i in range(50):
        clock.t += 0.1
        assert g.check("Car1", 100 * S + i * S // 10).action == OK
        for v in ("Car2", "Car3"):  # two consistent stale stamps in a row, from two sources, every frame
            assert g.check(v, 70 * S + i * S // 10).action == REJECT
    assert g.time_jumps == 0 and g.present == 100 * S + 49 * S // 10


def test_future_stamps_are_never_adopted_while_the_stream_lives_but_a_silent_timeline_is_left():
    clock = FakeClock()
    g = StampGuard(clock=clock)
    for i in range(30):
        clock.t += 0.1
        assert g.check("Car1", i * S // 10).action == OK
        assert g.check("Car2", 1000 * S + i).action == REJECT  # consistent future stamps, again and again
    assert g.present < 3 * S
    clock.t += 1.5  # the real source stopped for good: the next stamps become the present
    assert g.check("Car2", 1000 * S + 99).action == JUMP and g.present == 1000 * S + 99


def test_stamps_ahead_of_the_wall_clock_are_rejected_in_live_mode():
    wall = 1_800_000_000 * S
    g = StampGuard(wall_ns=lambda: wall)
    assert g.check("Car1", wall + 5 * S).action == REJECT   # even as the very first stamp
    assert g.check("Car1", wall - S // 10).action == OK
    assert g.check("Car2", wall + S // 2).action == OK      # within max_ahead of both


@pytest.mark.parametrize("mutate, why", [
    (lambda s: s.points.__setitem__((3, 1), np.nan), "non-finite"),
    (lambda s: s.points.__setitem__((0, 0), np.inf), "non-finite"),
    (lambda s: s.points.__setitem__((5, 2), 1e30), "beyond"),
    (lambda s: s.pose.__setitem__(0, np.nan), "pose"),
    (lambda s: s.pose.__setitem__(1, 1e30), "pose"),
    (lambda s: s.velocity.__setitem__(2, np.inf), "velocity"),
    (lambda s: s.points.__setitem__(slice(None), 3.0), "degenerate"),
    # review, nineteenth session: 2M-point sweeps from one vehicle held every link at 0.9 Hz
    (lambda s: setattr(s, "points", np.random.default_rng(0).uniform(-50, 50, (1_000_001, 3)).astype(np.float32)),
     "more than 1000000"),
])
def test_hostile_scan_content_is_rejected_and_counted(mutate, why):
    from nodes.scar import ScanGate
    asm = FrameAssembler(VEH, timeout_s=0.05)
    counters = {}
    gate = ScanGate(asm, counters)
    scan = examples.lidar_scan("Car1", seq=1, n_points=50)
    scan.points, scan.pose, scan.velocity = scan.points.copy(), scan.pose.copy(), scan.velocity.copy()
    mutate(scan)
    assert not gate.offer("/Car1/lidar", scan, 0.0)
    assert counters == {"rejected": 1, "time_jumps": 0} and asm.frames == {}
    from somv2v.input_guard import check_scan
    assert why in check_scan(scan.points, scan.pose, scan.velocity)
    ok = examples.lidar_scan("Car1", seq=1, n_points=50)
    assert not gate.offer("/Car2/lidar", ok, 0.0)  # a scan on another vehicle's topic
    assert gate.offer("/Car1/lidar", ok, 0.0) and counters["rejected"] == 2


def _finite_everywhere(state: msgs.ChannelState):
    """Every numeric field of a ChannelState is finite; the only documented exception is k_factor_db = -inf
    (LoS blocked) or +inf (LoS only). Never NaN."""
    for a in (state.delay_s, state.gain, state.doppler_hz):
        assert np.isfinite(a).all()
    for k, v in state.summary.items():
        assert not math.isnan(v), k
        assert math.isfinite(v) or k == "k_factor_db", (k, v)
    for v in state.timings_ms.values():
        assert math.isfinite(v)
    for s in state.sources:
        assert all(isinstance(x, int) for x in (s.stamp_ns, s.seq, s.pub_time_ns))
    assert state.delay_s.size > 0


@pytest.mark.parametrize("n_points", [0, 1, 5, 200])
def test_empty_and_sparse_clouds_are_valid_and_give_finite_channel_states(n_points):
    from nodes.channel import ChannelBank, MapGate
    from nodes.scar import ScanGate
    from nodes.scar_model import load_model
    from somv2v.channel.api import ChannelParams
    from somv2v.world.scenario import load_scenario
    links = select_links(load_scenario(), ["Car1-Car2", "Car2-Car1"])
    pipe = FramePipeline(links, load_model(None, 1))
    asm = FrameAssembler(["Car1", "Car2"], timeout_s=0.05)
    gate = ScanGate(asm, {})
    counters = {}
    mgate = MapGate(ChannelBank(ChannelParams.load("high")), counters)
    for seq in range(3):
        scans = fake_scans(["Car1", "Car2"], n_points=n_points, seed=seq)
        for v, s in scans.items():
            s.header.stamp_ns = seq * 100_000_000
            assert gate.offer(f"/{v}/lidar", s, 0.0)
        stamp, got = asm.ready(0.0)
        maps = pipe.run(got, stamp)
        assert len(maps) == 2
        for m in maps:
            out = mgate.process(f"/links/{m.link}/density", msgs.decode(msgs.encode(m)))
            assert len(out) == 1, counters
            _finite_everywhere(msgs.decode(msgs.encode(out[0][0])))
    assert counters["rejected"] == 0


@pytest.mark.parametrize("field, value", [("density", np.nan), ("density", -1.0), ("box", np.inf),
                                          ("tx_pose", np.nan), ("rx_velocity", 1e30), ("features", np.inf)])
def test_hostile_density_maps_are_rejected_and_no_nan_is_published(field, value):
    from nodes.channel import ChannelBank, MapGate
    from somv2v.channel.api import ChannelParams
    counters = {}
    gate = MapGate(ChannelBank(ChannelParams.load("high")), counters)
    m = examples.scatterer_map("Car1-Car2", seq=1)
    m.tx_pose[:], m.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
    a = getattr(m, field).copy()
    a.reshape(-1)[0] = value
    setattr(m, field, a)
    assert gate.process("/links/Car1-Car2/density", m) == [] and counters["rejected"] == 1
    good = examples.scatterer_map("Car1-Car2", seq=2)
    good.tx_pose[:], good.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
    assert gate.process("/links/Car2-Car1/density", good) == []  # wrong topic for its link
    (state, _), = gate.process("/links/Car1-Car2/density", good)
    _finite_everywhere(state)


@pytest.mark.parametrize("mutate, why", [
    (lambda m: m.timings_ms.update(x=math.nan), "timings_ms['x'] = nan"),
    (lambda m: m.timings_ms.update({"scar.total": math.inf}), "timings_ms['scar.total'] = inf"),
    (lambda m: setattr(m, "sources", [msgs.Source("Car9", 1, 1, 1), msgs.Source("Nobody", 1, 1, 2)]),
     "sources are scans of ['Car9', 'Nobody'], not of its link's Car1 and Car2"),
    (lambda m: setattr(m, "sources", m.sources[::-1]), "sources are scans of ['Car2', 'Car1']"),
    (lambda m: setattr(m, "sources", m.sources[:1]), "sources are scans of ['Car1']"),
])
def test_a_map_with_non_finite_timings_or_other_links_sources_is_rejected_and_its_state_never_published(mutate, why,
                                                                                                         caplog):
    """Review finding (30th session): channel copied a map's timings_ms into its ChannelState unchecked (NaN and
    inf reached every subscriber each frame), and published the sources it was given (Car9, Nobody on
    Car1-Car2), from which a subscriber computes latency. Such a map is counted and skipped; the next good one
    of the link gives a state; a map without sources (a producer that keeps none) is still used."""
    from nodes.channel import ChannelBank, MapGate
    from somv2v.channel.api import ChannelParams
    counters = {}
    gate = MapGate(ChannelBank(ChannelParams.load("high")), counters)

    def link_map(seq):
        m = examples.scatterer_map("Car1-Car2", seq=seq)
        m.tx_pose[:], m.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
        return m
    bad = link_map(1)
    mutate(bad)
    assert gate.process("/links/Car1-Car2/density", bad) == [] and counters["rejected"] == 1
    assert why in caplog.text   # the first rejection of its kind is logged, with the reason
    (state, _), = gate.process("/links/Car1-Car2/density", link_map(2))
    _finite_everywhere(state)
    assert all(math.isfinite(v) for v in state.timings_ms.values())
    bare = link_map(3)
    bare.sources = []
    assert len(gate.process("/links/Car1-Car2/density", bare)) == 1


def test_the_provenance_rule_says_why():
    from somv2v.input_guard import check_provenance
    src = [msgs.Source("Car1", 1, 1, 1), msgs.Source("Car2", 1, 1, 2)]
    assert check_provenance("Car1", "Car2", src, {"scar.total": 12.5, "n": 3}) is None
    assert check_provenance("Car1", "Car2", [], {}) is None
    assert "not of its link's Car1 and Car2" in check_provenance("Car1", "Car2", src[::-1], {})
    assert "not a finite number" in check_provenance("Car1", "Car2", src, {"a": math.nan})
    assert "not a finite number" in check_provenance("Car1", "Car2", src, {"a": True})


def test_channel_gate_resets_every_link_on_a_jump_back():
    from nodes.channel import ChannelBank, MapGate
    from somv2v.channel.api import ChannelParams
    counters = {}
    clock = FakeClock()
    gate = MapGate(ChannelBank(ChannelParams.load("high")), counters, StampGuard(clock=clock))

    def m(link, seq):
        x = examples.scatterer_map(link, seq=seq)
        x.tx_pose[:], x.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
        return x
    for seq in range(50, 53):
        for link in ("Car1-Car2", "Car2-Car1"):
            assert len(gate.process(f"/links/{link}/density", m(link, seq))) == 1
        clock.t += 0.1
    clock.t += 0.3  # scar restarted: its maps start again from 0
    assert gate.process("/links/Car1-Car2/density", m("Car1-Car2", 0)) == []
    out = gate.process("/links/Car2-Car1/density", m("Car2-Car1", 0))
    assert [s.link for s, _ in out] == ["Car1-Car2", "Car2-Car1"]  # the held map and this one
    assert counters["time_jumps"] == 1 and all(ch.last_t_s == 0.0 for ch in gate.bank.links.values())


def test_check_channel_state_catches_nan_and_inf():
    d, g, f = np.zeros(3), np.ones(3, np.complex64), np.zeros(3)
    ok = {"distance_m": 1.0, "k_factor_db": -math.inf, "rms_delay_spread_s": 0.0, "doppler_spread_hz": 0.0,
          "path_gain_db": -90.0}
    assert check_channel_state(d, g, f, ok) is None
    assert check_channel_state(d, g, f, dict(ok, path_gain_db=-math.inf))
    assert check_channel_state(d, g, f, dict(ok, k_factor_db=math.nan))
    assert check_channel_state(d, np.array([np.nan], np.complex64), f, ok)


def test_topic_list_shows_rejected_and_time_jumps_per_node():
    import os
    import subprocess
    import sys
    import time
    from pathlib import Path

    from runtime.graph import free_port
    from runtime.transport import Node
    root = Path(__file__).resolve().parent.parent
    uri = f"tcp://127.0.0.1:{free_port()}"
    env = dict(os.environ, SOMV2V_MASTER_URI=uri)
    m = subprocess.Popen([sys.executable, "-m", "runtime.runner", "master"], env=env, cwd=root)
    try:
        wait_for_master(uri, proc=m)
        with Node("guarded", master_uri=uri) as node:
            node.advertise("/x/lidar", "LidarScan")
            node.count("rejected", 7)
            node.count("time_jumps")
            end = time.monotonic() + 5
            while not node.master_seen and time.monotonic() < end:
                node.spin_once(0.05)
            node.spin_once(0.05)
            out = subprocess.run([sys.executable, "-m", "runtime.cli", "topic", "list"], env=env, cwd=root,
                                 capture_output=True, text=True, timeout=30).stdout
        (row,) = [l for l in out.splitlines() if l.startswith("guarded")]
        assert row.split()[:3] == ["guarded", "7", "1"], out
        assert "rejected" in out and "time_jumps" in out
    finally:
        m.terminate()
        m.wait(5)


@pytest.mark.parametrize("density, box, why", [
    (9999.0, [-50.0, -10.0, 50.0, 10.0], "scatterers asked for"),   # each value under max_density (1e4 / m^2)
    (1.0, [-9999.0, -9999.0, 9999.0, 9999.0], "box side"),           # each coordinate under max_coord_m
    (0.3, [-50.0, -10.0, 50.0, 10.0], "scatterers asked for"),       # 600 scatterers: plausible values, too many
])
def test_a_map_asking_for_too_many_scatterers_is_rejected_and_the_node_goes_on(density, box, why):
    """Review (hostile-input probe, eighteenth session): a map of 9,999 scatterers / m^2, or of 1 / m^2 over a
    20 km box, passed every per-value check; the channel node then sampled millions of scatterers, stuck in
    its clustering at 13 GB, and every link stopped. The count the model would sample is bounded now."""
    from nodes.channel import ChannelBank, MapGate
    from somv2v.channel.api import ChannelParams
    from somv2v.input_guard import check_density_map
    counters = {}
    gate = MapGate(ChannelBank(ChannelParams.load("high")), counters)
    m = examples.scatterer_map("Car1-Car2", seq=1)
    m.tx_pose[:], m.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
    m.density = np.full((10, 10), density, np.float32)
    m.box = np.array(box)
    bad = check_density_map(m.density, m.box, m.features, m.tx_pose, m.rx_pose, m.tx_velocity, m.rx_velocity)
    assert bad is not None and why in bad
    assert gate.process("/links/Car1-Car2/density", m) == [] and counters["rejected"] == 1
    good = examples.scatterer_map("Car1-Car2", seq=2)
    good.tx_pose[:], good.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
    (state, _), = gate.process("/links/Car1-Car2/density", good)
    _finite_everywhere(state)


def test_one_source_stepping_its_stamps_ahead_cannot_walk_the_present_away_from_the_others():
    """Review (hostile-input probe, eighteenth session): maps on one link's topic, each stamped 0.9 s after the
    one before (every one within max_ahead_s of the newest stamp), moved the channel node's present 9 s a second;
    the real maps of every other link were then rejected as behind it, and all links stopped for as long as
    the attack went on. The present is the lower median of the live sources' stamps now: one source cannot
    move it, so every other link goes on, the walk is rejected after its first step, and the walked link's
    own maps are taken again once they pass that one step (0.9 s)."""
    clock = FakeClock()
    g = StampGuard(clock=clock)
    links = ["Car1-Car2", "Car2-Car1", "Car1-Car3", "Car3-Car1"]
    for i in range(10):
        clock.t += 0.1
        for ln in links:
            assert g.check(ln, 100 * S + i * S // 10).action == OK
    hostile = 100 * S + 9 * S // 10
    verdicts, own = [], []
    for i in range(10, 90):    # 8 s of attack at 10 Hz, beside the live links
        clock.t += 0.1
        hostile += 9 * S // 10
        verdicts.append(g.check("Car1-Car2", hostile).action)
        own.append(g.check("Car1-Car2", 100 * S + i * S // 10 + 1).action)   # the link's real map
        for ln in links[1:]:
            assert g.check(ln, 100 * S + i * S // 10).action == OK, (i, ln)
    assert verdicts[0] == OK and set(verdicts[1:]) == {REJECT}   # the first step is within max_ahead
    assert set(own[10:]) == {OK}     # the walked link's own maps: back within one step of 0.9 s
    assert g.time_jumps == 0


def test_a_lone_source_still_moves_the_present_and_a_stopped_majority_does_not_hold_it_back():
    """The lower median is over the sources heard within resync_s: links that stopped do not pin the present
    at their old stamps (the live ones would be rejected as ahead of it)."""
    clock = FakeClock()
    g = StampGuard(clock=clock)
    for i in range(5):
        clock.t += 0.1
        for ln in ("A", "B", "C"):
            assert g.check(ln, i * S // 10).action == OK
    for i in range(5, 40):   # B and C stop; A goes on alone for 3.5 s
        clock.t += 0.1
        assert g.check("A", i * S // 10).action == OK, i
    clock.t += 0.1
    assert g.check("B", 40 * S // 10).action == OK   # B comes back on the live timeline


@pytest.mark.parametrize("rate, max_ahead_s", [(1, 1.0), (2, 1.0), (5, 1.0), (1, 0.3)])
def test_a_stopped_source_never_holds_back_the_one_that_goes_on(rate, max_ahead_s):
    """Review of the median (eighteenth session): with two sources and one stopping, stamps that run faster
    than the clock (a replay at 2x, 5x) or a max_ahead_s under resync_s must not get the live source's
    stamps rejected or a time jump made up, as a median that the stopped source pinned did."""
    clock = FakeClock()
    g = StampGuard(max_ahead_s=max_ahead_s, max_behind_s=max_ahead_s, clock=clock)
    for i in range(100):
        clock.t += 0.1 / rate
        for v in (("Car1", "Car2") if i < 50 else ("Car1",)):
            assert g.check(v, i * S // 10).action == OK, (i, v)
    assert g.rejected == 0 and g.time_jumps == 0


@pytest.mark.parametrize("hz", [0.95, 0.8, 0.5, 0.2])
def test_sources_slower_than_one_hertz_make_no_time_jumps(hz):
    """Review, nineteenth session: sensors at 0.95 Hz or slower (or frames that scar took over a second for)
    stepped their stamps past max_ahead_s after resync_s of quiet, so every frame was a time jump that reset
    every link's channel state. A step as long as the time that passed is progress."""
    clock = FakeClock()
    g = StampGuard(clock=clock)
    for i in range(12):
        clock.t = i / hz
        for v in VEH:
            assert g.check(v, int(i / hz * S)).action == OK, (i, v)
    assert g.rejected == 0 and g.time_jumps == 0
    # while the stream keeps its pace, a stamp just past max_ahead_s is still refused: the room grows with the
    # clock time since the last accepted stamp (here 0.01 s), not with the sensors' period
    clock.t += 0.01
    assert g.check("Car1", int(11 / hz * S) + 11 * S // 10).action == REJECT


def test_a_glitch_after_a_stall_is_still_refused():
    """Review of the allowance: max_ahead plus the time since the last accepted stamp let a scan 0.9 s ahead of
    the next frame through after a 0.9 s stall of a 10 Hz stream (and that vehicle's real scans were then
    refused as behind it). The larger of the two, times 1.5, is the room."""
    clock = FakeClock()
    g = StampGuard(clock=clock)
    for i in range(20):
        clock.t = 0.1 * i
        for v in VEH:
            assert g.check(v, i * S // 10).action == OK
    clock.t = 2.8                 # a 0.9 s stall of the graph; the sensors' stamps went on: next frame 2.8 s
    assert g.check("Car1", 37 * S // 10).action == REJECT        # 0.9 s ahead of that frame
    for v in VEH:
        assert g.check(v, 28 * S // 10).action == OK


@pytest.mark.parametrize("hz", [5, 2, 0.8])
def test_a_stale_duplicate_stream_never_takes_over_slow_live_sensors(hz):
    """Review, nineteenth session: with the live sensors at 2 Hz or slower, the fixed jump_quiet_s fell between
    every two of their frames, so two stamps of a duplicate /Car1/lidar publisher 30 s behind (at 10 Hz)
    confirmed a jump back to it, and every live scan was refused from then on."""
    clock = FakeClock()
    g = StampGuard(clock=clock)
    live_ok = live_n = stale_ok = 0
    # the duplicate starts once the live sensors have shown their pace (two frames: until then a source's pace
    # is unknown and resync_s stands in for it)
    events = sorted([(k / hz, "live", v) for k in range(int(8 * hz) + 3) for v in VEH] +
                    [(2 / hz + 0.05 + k / 10, "stale", "Car1") for k in range(60)])
    for t, kind, v in events:
        clock.t = t
        ok = g.check(v, int((t - (30 if kind == "stale" else 0) + 100) * S)).action == OK
        if kind == "live":
            live_n += 1
            live_ok += ok
        else:
            stale_ok += ok
    assert live_ok == live_n and stale_ok == 0 and g.time_jumps == 0, (live_ok, live_n, stale_ok)


def test_a_frame_of_one_vehicles_glitch_stamp_does_not_discard_the_others():
    """Review, nineteenth session: one Car1 scan stamped 0.5 s ahead (within max_ahead_s) formed a frame of
    Car1 alone; when it timed out it was the newest ready frame, so every older frame was discarded and the
    next 0.5 s of every vehicle's scans were dropped as stragglers, uncounted: all 18 links blank."""
    links = [("Car1-Car2", "Car1", "Car2"), ("Car2-Car3", "Car2", "Car3"), ("Car1-Car3", "Car1", "Car3")]
    asm = FrameAssembler(VEH, timeout_s=0.05, links=links)
    clock = FakeClock()
    asm.guard.clock = clock
    got = []
    for k in range(1, 12):
        clock.t = 0.1 * k
        if k == 5:
            asm.add(examples.lidar_scan("Car1", seq=99, n_points=20, stamp_ns=(k + 5) * S // 10), clock.t)
        for v in VEH:
            asm.add(examples.lidar_scan(v, seq=k, n_points=20, stamp_ns=k * S // 10), clock.t + 0.01)
        for dt in (0.02, 0.08):
            r = asm.ready(clock.t + dt)
            if r is not None:
                got.append((r[0] * 10 // S, tuple(sorted(r[1]))))
    stamps = [k for k, _ in got]
    assert stamps == list(range(1, 12)), got       # every frame processed, none of them skipped
    # Car1's own scans between its glitch and the real stream's catching up are behind its last stamp: only
    # Car1 misses them; its links are back once its real stamps pass the glitch
    assert all(v == tuple(VEH) for k, v in got if k < 5 or k > 10), got
    assert all(v == ("Car2", "Car3") for k, v in got if 5 <= k <= 10), got
    assert asm.unlinked == 1 and asm.late == 0


def test_a_pose_that_jumps_farther_than_its_speed_allows_resets_that_link_only():
    """Review, nineteenth session: Car1's pose jumping 1 km (a relocalisation) for 2 s went on as a 900 m link
    with the 100 m link's time-consistent scatterers, uncounted. Motion the speeds explain resets nothing."""
    from nodes.channel import ChannelBank, MapGate
    from somv2v.channel.api import ChannelParams
    counters = {}
    gate = MapGate(ChannelBank(ChannelParams.load("high")), counters)
    resets = []

    def maps(seq, jump=0.0):
        out = []
        for link in ("Car1-Car2", "Car3-Car4"):
            m = examples.scatterer_map(link, seq=seq)
            x = 1.0 * seq + (jump if link == "Car1-Car2" else 0.0)   # 10 m/s for 0.1 s a frame
            m.tx_pose[:], m.rx_pose[:] = [x - 20.0, 0.0, 1.8, 0.0], [x + 20.0, 0.0, 1.8, 0.0]
            m.tx_velocity[:], m.rx_velocity[:] = [10.0, 0, 0], [10.0, 0, 0]
            out.append((f"/links/{link}/density", m))
        return out

    for seq in range(1, 6):
        assert len(gate.process_many(maps(seq))) == 2
        if seq == 1:
            for name, ch in gate.bank.links.items():
                ch.reset = (lambda n, f: lambda: (resets.append(n), f())[1])(name, ch.reset)
    assert counters["pose_jumps"] == 0 and resets == []
    assert len(gate.process_many(maps(6, jump=1000.0))) == 2     # used: the new pose may be the right one
    assert counters["pose_jumps"] == 1 and resets == ["Car1-Car2"]
    assert len(gate.process_many(maps(7, jump=1000.0))) == 2     # from there on it moves as its speed says
    assert counters["pose_jumps"] == 1
    gate.process_many(maps(8))                                    # and back
    assert counters["pose_jumps"] == 2 and resets == ["Car1-Car2"] * 2


WALL0 = 1_000 * S   # the fake wall clock's epoch (publish times are wall-clock ns)


def _guard(clock):
    return StampGuard(clock=clock, wall_ns=lambda: WALL0 + int(clock.t * S))


@pytest.mark.parametrize("max_queued_s", [1.0, 0.0])
@pytest.mark.parametrize("stall_s,backlog", [(1.5, 1), (2.5, 1), (5.0, 1), (5.0, 13)])
def test_a_node_stopped_for_seconds_goes_on_with_the_live_stream_when_it_wakes(stall_s, backlog, max_queued_s):
    """A fault probe (21st session): a scar or channel node stopped for 2.5-5 s (SIGSTOP; a stall) first read
    the messages queued before the stop, which were accepted (the clock had moved on), and their arrival
    time then made the live messages after them look a stall ahead: refused for about a second, then taken
    back as a time jump that reset every link's channel state. A queued message is dated by when it was sent
    (its publish time), not by when it was read. Since the 23rd session's restart probe a message queued over
    max_queued_s is refused as stale (the node then published seconds-old results as live); with 0 it is used."""
    clock = FakeClock()
    g = StampGuard(clock=clock, wall_ns=lambda: WALL0 + int(clock.t * S), max_queued_s=max_queued_s)
    for i in range(20):
        clock.t = 0.1 * i
        for v in VEH:
            assert g.check(v, i * S // 10, None, WALL0 + i * S // 10).action == OK
    clock.t = 1.9 + stall_s   # the node wakes; its sockets still hold the frames sent from 2.0 s on, read at once
    stale = 0
    for k in range(backlog):
        clock.t += 0.001
        for v in VEH:
            queued = clock.t - (20 + k) / 10
            verdict = g.check(v, (20 + k) * S // 10, None, WALL0 + (20 + k) * S // 10)
            if max_queued_s and queued > max_queued_s:
                assert verdict.action == REJECT and verdict.reason.startswith(STALE), verdict
                assert verdict.queued_s == pytest.approx(queued, abs=0.01)
                stale += 1
            else:
                assert verdict.action == OK, verdict
    first_live = round((1.9 + stall_s) * 10) + 1
    for i in range(first_live, first_live + 10):   # the sensors went on: the live frames after it
        clock.t = 0.1 * i + 0.001
        for v in VEH:
            assert g.check(v, i * S // 10, None, WALL0 + i * S // 10).action == OK, (i, v)
    assert g.rejected == stale and g.time_jumps == 0
    assert stale == (len(VEH) * backlog if max_queued_s else 0)
    # the room ahead is back to max_ahead_s once the stream keeps its pace again
    clock.t += 0.01
    assert g.check("Car1", (first_live + 9) * S // 10 + 11 * S // 10, None, WALL0 + int(clock.t * S)).action == REJECT


def test_a_glitch_after_a_sources_own_stall_is_still_refused():
    """Review of the first fix (it dated a stamp by the stamps' pace): a source that stalls itself (a late
    simulator re-anchors, a driver pauses) goes on with stamps where they stopped, sent on arrival; a glitch 3 s
    ahead a second later was let through and the source's next 30 scans refused as behind it."""
    clock = FakeClock()
    g = _guard(clock)
    for i in range(20):
        clock.t = 0.1 * i
        for v in VEH:
            assert g.check(v, i * S // 10, None, WALL0 + int(clock.t * S)).action == OK
    for k in range(10):          # 5 s later, every sensor goes on where it stopped, sending on arrival
        clock.t = 6.9 + 0.1 * k
        for v in VEH:
            assert g.check(v, (20 + k) * S // 10, None, WALL0 + int(clock.t * S)).action == OK
    clock.t += 0.01
    assert g.check("Car1", 29 * S // 10 + 3 * S, None, WALL0 + int(clock.t * S)).action == REJECT
    assert g.rejected == 1 and g.time_jumps == 0


def test_a_map_published_late_by_a_stalled_scar_is_dated_by_its_scans():
    """The channel's side of a stalled scar node: scar wakes, publishes the frame it held (its scans sent 5 s
    ago), then the live one 5 s ahead; dated by the scans' publish time, the held one is stale (refused since the
    23rd session) and the live maps are not refused."""
    clock = FakeClock()
    g = _guard(clock)
    links = ["Car1-Car2", "Car2-Car1"]
    for i in range(20):
        clock.t = 0.1 * i + 0.02      # scar's 20 ms after the scans
        for ln in links:
            assert g.check(ln, i * S // 10, None, WALL0 + i * S // 10).action == OK
    clock.t = 6.9                     # the held frame (stamp 2.0, its scans sent at 2.0 s) comes out now
    for ln in links:
        v = g.check(ln, 20 * S // 10, None, WALL0 + 20 * S // 10)
        assert v.action == REJECT and v.reason.startswith(STALE) and "4.9 s" in v.reason, v
    for i in range(69, 75):
        clock.t = 0.1 * i + 0.02
        for ln in links:
            assert g.check(ln, i * S // 10, None, WALL0 + i * S // 10).action == OK, i
    assert g.rejected == 2 and g.time_jumps == 0


def test_a_publisher_clock_offset_is_not_taken_for_a_queue():
    """The publish times are another host's wall clock: an offset of minutes, or a step, is the latency floor,
    so it never widens the room ahead."""
    clock = FakeClock()
    g = _guard(clock)
    for i in range(40):
        clock.t = 0.1 * i
        off = -300 * S if i < 20 else 200 * S      # the publisher's clock 5 min behind, then stepped 8 min on
        for v in VEH:
            g.check(v, i * S // 10, None, WALL0 + int(clock.t * S) + off)
    clock.t += 0.01
    assert g.check("Car1", 39 * S // 10 + 11 * S // 10, None, WALL0 + int(clock.t * S) + 200 * S).action == REJECT


def test_frames_stop_waiting_for_a_vehicle_that_never_comes():
    """A probe of other layouts (21st session): a scenario naming a vehicle the sensors do not publish (Alpha for
    Car1) held every frame for the whole frame timeout, so the other links ran at twice their latency, silently.
    After ABSENT_S without a scan the vehicle is absent: frames complete without it (and the node says so)."""
    asm = FrameAssembler(VEH, timeout_s=0.06)
    t = 0.0
    waited = []
    for seq in range(1, 60):          # Car3 never publishes; 10 Hz
        t = 0.1 * seq
        for v in ("Car1", "Car2"):
            asm.add(examples.lidar_scan(v, seq=seq, n_points=20), t)
        got = asm.ready(t)            # complete at once, or only at the timeout
        waited.append(got is None)
        if got is None:
            assert asm.ready(t + 0.061) is not None
    assert all(waited[:25]) and not any(waited[31:])   # waits while Car3 may still come, then no more
    assert asm.absent(t) == {"Car3"}
    asm.add(examples.lidar_scan("Car3", seq=60, n_points=20), 6.0)   # back: frames wait for it again
    assert asm.absent(6.0) == set()


def test_no_vehicle_is_absent_when_all_have_gone_quiet():
    """A bag-play probe: at the end of every `bag play`, scar said the vehicles whose scans had stopped a moment
    first were absent "while others arrive", though nothing arrived at all."""
    asm = FrameAssembler(VEH, timeout_s=0.06)
    for seq in range(1, 50):
        for v in (VEH if seq < 40 else VEH[:2]):    # Car3 ends first, then all
            asm.add(examples.lidar_scan(v, seq=seq, n_points=20), 0.1 * seq)
        asm.ready(0.1 * seq + 0.07)
    assert asm.absent(4.9 + 2.0) == set() and asm.absent(4.9 + 10.0) == set()


def test_scar_logs_the_first_rejection_of_each_kind_of_reason(caplog):
    """A client probe (22nd session): 20 scans with NaN points were counted but never logged, because three
    scans of an unknown vehicle came first and after them only every 100th rejection was."""
    import logging

    from nodes.scar import ScanGate
    gate = ScanGate(FrameAssembler(VEH, timeout_s=0.05), {})
    with caplog.at_level(logging.WARNING, logger="scar"):
        for k in range(5):
            gate.offer("/Car1/lidar", examples.lidar_scan("Car9", seq=k, n_points=50), 0.0)
        for k in range(5):
            s = examples.lidar_scan("Car1", seq=k, n_points=50)
            s.points = s.points.copy()
            s.points[k] = np.nan
            gate.offer("/Car1/lidar", s, 0.0)
    lines = [r.getMessage() for r in caplog.records if "rejected scan" in r.getMessage()]
    assert len(lines) == 4, lines          # #1-3 of Car9, then the first NaN one
    assert "non-finite point" in lines[-1], lines


def test_a_long_backlog_stays_stale_to_its_end_and_a_clock_step_is_not_a_stall():
    """A restart probe (23rd session): a channel worker SIGSTOPped 15 s read ~150 queued maps a link on waking;
    the latency floor crept toward them (2 % a message), so the backlog's end would pass as fresh. While the node
    is stalled the floor stays. A sender's clock step with no stall of this node is not stale at all."""
    clock = FakeClock()
    g = _guard(clock)
    for i in range(20):
        clock.t = 0.1 * i
        assert g.check("Car1", i * S // 10, None, WALL0 + i * S // 10).action == OK
    clock.t = 17.0                        # woken after 15 s: 150 queued scans, read within 0.15 s
    for k in range(150):
        clock.t += 0.001
        v = g.check("Car1", (20 + k) * S // 10, None, WALL0 + (20 + k) * S // 10)
        if clock.t - (20 + k) / 10 > 1.0 + 1e-6:       # sent more than max_queued_s before
            assert v.action == REJECT and v.reason.startswith(STALE) and "nothing for 15.1 s" in v.reason, (k, v)
            assert v.queued_s == pytest.approx(clock.t - (20 + k) / 10, abs=0.01)   # not capped at 10 s
        else:
            assert v.action == OK and k >= 140, (k, v)
    for i in range(171, 181):             # the live stream
        clock.t = 0.1 * i
        assert g.check("Car1", i * S // 10, None, WALL0 + i * S // 10).action == OK, i
    # the sender's wall clock steps back 5 s (its publish times look 5 s old), this node checking all along
    for i in range(181, 231):
        clock.t = 0.1 * i
        assert g.check("Car1", i * S // 10, None, WALL0 + i * S // 10 - 5 * S).action == OK, i


def test_only_a_stall_of_this_node_makes_a_message_stale():
    """Review of the stale rule (23rd session): by age alone it refused a map of a frame scar took 1.3 s over,
    most of a looped replay of maps (their sources keep the recording's publish times), and a lossless
    `bag play -r 0` queueing behind a busy node. None is this node stalling."""
    clock = FakeClock()
    g = _guard(clock)
    for i in range(20):                   # maps: the scans sent at i/10, the map 20 ms later
        clock.t = 0.1 * i + 0.02
        assert g.check("L", i * S // 10, None, WALL0 + i * S // 10, WALL0 + int(clock.t * S)).action == OK
    clock.t = 2.0 + 1.3                   # scar took 1.3 s over the next frame: its map is sent and read now
    assert g.check("L", 20 * S // 10, None, WALL0 + 20 * S // 10, WALL0 + int(clock.t * S)).action == OK
    for k in range(30):                   # a looped replay: the sources' times are 10 s old, the map is fresh
        clock.t += 0.1
        assert g.check("L", (21 + k) * S // 10, None, WALL0 + int(clock.t * S) - 10 * S,
                       WALL0 + int(clock.t * S)).action == OK, k
    for k in range(300):                  # -r 0: messages wait ever longer behind a busy node that checks on
        clock.t += 0.05
        assert g.check("L", (60 + k) * S // 10, None, WALL0 + (60 + k) * S // 100,
                       WALL0 + (60 + k) * S // 100).action == OK, k
    assert g.rejected == 0


def test_a_vehicle_that_comes_back_a_little_after_the_others_is_taken_again():
    """A restart probe (23rd session): Car1 published 20 ms after Car2 and Car3 (inside the frame timeout) and
    was silent 5 s. Absent, frames no longer waited for it, so each of its scans came after its frame had gone
    out: late, never heard, absent for good (its links at 0 Hz while it sent at 10 Hz)."""
    asm = FrameAssembler(VEH, timeout_s=0.06)
    with_car1 = []
    for seq in range(1, 151):            # 15 s at 10 Hz; Car1 silent from 5 s to 10 s
        t = 0.1 * seq
        for v in ("Car2", "Car3"):
            asm.add(examples.lidar_scan(v, seq=seq, n_points=20), t)
        got = asm.ready(t)
        car1 = not (50 <= seq < 100)
        if car1:
            asm.add(examples.lidar_scan("Car1", seq=seq, n_points=20), t + 0.02)
        got = got or asm.ready(t + 0.02) or asm.ready(t + 0.061)
        with_car1.append("Car1" in got[1])
    assert all(with_car1[:49]) and not any(with_car1[49:99])    # with_car1[i] is seq i + 1
    assert all(with_car1[101:]), with_car1[99:]            # back within two frames
    assert asm.absent(15.0) == set()


def test_a_frame_held_by_a_stopped_node_is_dropped_not_published_seconds_old():
    """A restart probe (23rd session): scar SIGSTOPped 15 s published, on waking, the frames it had half-built
    (and the scans queued before the stop) as live, 14-15 s old."""
    asm = FrameAssembler(VEH, timeout_s=0.06)
    for v in VEH[:2]:
        asm.add(examples.lidar_scan(v, seq=1, n_points=20), 0.0)
    assert asm.ready(0.01) is None                 # waiting for Car3
    assert asm.ready(15.0) is None and asm.stale == 1   # woken 15 s later: dropped
    assert frame(asm, 2, 15.1)[0] == 2 * 100_000_000     # the next frame goes on


def test_a_vehicle_whose_scans_are_all_refused_is_not_said_to_send_none():
    """A restart probe (23rd session): Car1's stamps restarted while Car2 and Car3 went on; its scans, sent at
    10 Hz, were all refused, and the node said "no scan from /Car1/lidar for 3 s"."""
    from nodes.scar import ScanGate
    gate = ScanGate(FrameAssembler(VEH, timeout_s=0.05), {})
    for seq in range(50, 60):
        for v in VEH:
            gate.offer(f"/{v}/lidar", examples.lidar_scan(v, seq=seq, n_points=20), 0.1 * seq)
    assert gate.why_absent("/Car1/lidar", 3.0).startswith("no scan from /Car1/lidar")
    gate.offer("/Car1/lidar", examples.lidar_scan("Car1", seq=1, n_points=20), 6.0)   # its clock went back
    why = gate.why_absent("/Car1/lidar", 3.0)
    assert "arrive but none was usable" in why and " s behind " in why and "clock went back" in why, why


def test_a_frame_timeout_over_a_second_is_kept():
    """Review (23rd session): the 1 s drop of a held frame came before a frame_timeout_ms of 2000."""
    asm = FrameAssembler(VEH, timeout_s=2.0)
    for v in VEH[:2]:
        asm.add(examples.lidar_scan(v, seq=1, n_points=20), 0.0)
    assert asm.ready(1.5) is None
    got = asm.ready(2.1)
    assert got is not None and set(got[1]) == set(VEH[:2]) and asm.stale == 0


def test_a_frame_scar_was_stopped_in_is_not_published_and_a_stop_is_said_once(caplog):
    """A re-probe (23rd session): scar SIGSTOPped 15 s refused the queued scans, but the frame it was working on
    went out as live, 15 s old; and the episode took four or five lines (three rejections, the hundredth, the
    summary) where the docs promise one."""
    import logging

    from nodes.scar import ScanGate, stalled_in_frame
    recent = [40.0] * 20
    assert stalled_in_frame(15_040.0, recent)                 # stopped in the frame
    assert not stalled_in_frame(900.0, recent)                # slow, not a second
    assert not stalled_in_frame(1_300.0, [1_200.0] * 20)      # slow on every frame: still published
    assert not stalled_in_frame(15_000.0, [])                 # nothing to judge by
    clock = FakeClock()
    asm = FrameAssembler(VEH, timeout_s=0.05, guard=StampGuard(clock=clock, wall_ns=lambda: WALL0 + int(clock.t * S)))
    gate = ScanGate(asm, {})

    def scan(v, i):
        s = examples.lidar_scan(v, seq=i, n_points=20, stamp_ns=i * S // 10)
        s.header.pub_time_ns = WALL0 + i * S // 10
        return s
    with caplog.at_level(logging.WARNING, logger="scar"):
        for i in range(20):
            clock.t = 0.1 * i
            for v in VEH:
                assert gate.offer(f"/{v}/lidar", scan(v, i), clock.t)
        clock.t = 17.0                                        # woken: 150 frames queued
        for i in range(20, 170):
            clock.t += 0.0005
            for v in VEH:
                gate.offer(f"/{v}/lidar", scan(v, i), clock.t)
        for i in range(171, 175):
            clock.t = 0.1 * i
            for v in VEH:
                assert gate.offer(f"/{v}/lidar", scan(v, i), clock.t)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and lines[0].startswith("dropped ") and "stale scans" in lines[0], lines
    assert gate.counters["stale"] == gate.counters["rejected"] > 300


class _TwoCars:
    """Car1 and Car2 at 10 Hz, sim-time stamps (not wall-clock ones), each scan published 5 ms before it is
    checked: the helper of the dating tests below (a hostile-input review, 30th session)."""

    def __init__(self):
        self.clock = FakeClock()
        self.g = StampGuard(clock=self.clock, wall_ns=self.wall)
        self.k = 0

    def wall(self):
        return 1_700_000_000 * S + int(self.clock.t * S)

    def frame(self) -> dict:
        r = {v: self.g.check(v, self.k * S // 10, None, self.wall() - 5_000_000).action for v in ("Car1", "Car2")}
        self.k += 1
        self.clock.t += 0.1
        return r

    def ahead_12_s(self):
        return self.g.check("Car1", (self.k + 120) * S // 10, None, self.wall() - 5_000_000)


@pytest.mark.parametrize("used", [False, True])
def test_a_scan_dated_an_hour_ahead_does_not_open_the_present_to_a_stamp_12_s_ahead(used):
    """Review finding (30th session): a refused repeat of Car2's scan with pub_time_ns an hour in the future set
    Car2's latency floor an hour back; every real Car2 scan then read as queued 10 s, the present as 10 s old, and
    one Car1 scan stamped 12 s ahead passed as progress: the next 30 real Car1 scans were all refused as behind it
    (live: both links dark for 12 s). Refused (a repeated stamp) or used (the next stamp, raced ahead of the real
    scan), the future-dated message must not move the floor."""
    c = _TwoCars()
    for _ in range(50):
        c.frame()
    stamp = (c.k - 1) * S // 10 + (S // 10 if used else 0)
    v = c.g.check("Car2", stamp, None, c.wall() + 3600 * S)
    assert v.action == (OK if used else REJECT) and v.queued_s == 0.0
    for _ in range(3):
        c.frame()
    assert c.ahead_12_s().action == REJECT
    got = [c.frame() for _ in range(30)]
    assert all(r["Car1"] == OK for r in got)
    assert sum(r["Car2"] == OK for r in got) >= 29   # (the raced stamp's real scan is a repeat)


def test_a_refused_message_teaches_the_guard_nothing_about_its_sources_latency():
    c = _TwoCars()
    for _ in range(10):
        c.frame()
    floor = dict(c.g.latency_floor)
    assert c.g.check("Car2", (c.k - 1) * S // 10, None, c.wall() - 3 * S).action == REJECT   # a repeat, 3 s late
    assert c.g.check("Car2", (c.k + 300) * S // 10, None, c.wall() - 100 * S).action == REJECT   # 30 s ahead
    assert c.g.latency_floor == floor


def test_a_sources_clock_stepped_an_hour_on_for_good_is_followed_after_a_few_seconds():
    """The other side of the rule: a sender whose clock really stepped forward (its every message dated an hour
    ahead) is a clock step, not a hostile message: its messages read as not queued, are used all along, and after
    STALE_ADOPT_S its floor follows, so a backlog is measured again."""
    c = _TwoCars()
    for _ in range(20):
        c.frame()
    for i in range(50):
        stamp = c.k * S // 10
        assert c.g.check("Car1", stamp, None, c.wall() + 3600 * S).action == OK
        v = c.g.check("Car2", stamp, None, c.wall() - 5_000_000)
        assert v.action == OK
        c.k += 1
        c.clock.t += 0.1
    assert c.g.latency_floor["Car1"] == pytest.approx(-3600 * S, abs=0.1 * S)   # adopted
    c.clock.t += 0.01
    assert c.g._queued_s("Car1", c.wall() + 3600 * S - 4 * S)[0] == pytest.approx(4, abs=0.1)   # dated again


def test_a_first_message_dated_an_hour_ahead_is_outlived_in_a_few_seconds():
    """A source's floor starts at its first message's latency: a first message dated an hour ahead made every
    later one look queued until the floor had crept back (~640 messages). A run of messages more than
    MAX_QUEUED_S late that lasts STALE_ADOPT_S sets the floor to them: after that, a stamp 12 s ahead is refused."""
    c = _TwoCars()
    assert c.g.check("Car2", 0, None, c.wall() + 3600 * S).action == OK
    c.k = 1
    c.clock.t += 0.1
    for _ in range(40):
        assert c.frame() == {"Car1": OK, "Car2": OK}
    assert c.ahead_12_s().action == REJECT
    assert all(c.frame()["Car1"] == OK for _ in range(20))


def test_a_channel_worker_stopped_while_it_publishes_a_frame_withholds_the_rest_of_it():
    """Fault review (30th session): a channel worker SIGSTOPped for 3.5 s, then resumed, published a whole frame
    3.6 s old as live (its stale-map rule runs before the model, and the stop fell after it). publish_frame stops
    once the frame's work has taken far longer than the recent frames' (scar's stalled_in_frame), and counts it."""
    import collections
    from nodes.channel import publish_frame

    class Pub:
        def __init__(self):
            self.sent = []

        def publish(self, m, renumber=False):
            self.sent.append(m)
            clock.t += step.pop(0) if step else 0.001

    clock = FakeClock()
    links = [f"Car1-Car{k}" for k in range(2, 8)]
    out = {ln: (Pub(), Pub()) for ln in links}

    def frame(stamp):
        return [(examples.channel_state(ln, seq=stamp), examples.scatterer_map(ln, seq=stamp)) for ln in links]
    recent, counters = collections.deque(maxlen=50), {}
    now_ns = lambda: int(clock.t * S)   # noqa: E731
    step = []
    for k in range(1, 21):                 # twenty ordinary frames: ~12 ms of work each
        start = now_ns()
        assert publish_frame(frame(k), out, {None: start}, start, start, recent, counters, now_ns) == len(links)
    assert counters.get("stale_frames", 0) == 0 and len(recent) == 20
    step[:] = [0.001, 3.5]                 # stopped 3.5 s right after its second state went out
    start = now_ns()
    assert publish_frame(frame(21), out, {None: start}, start, start, recent, counters, now_ns) == 2
    assert counters["stale_frames"] == 1
    assert sum(m.header.seq == 21 for s, _ in out.values() for m in s.sent) == 2
    assert sum(m.header.seq == 21 for _, sc in out.values() for m in sc.sent) == 0    # no scatterers of it either
    start = now_ns()                       # the next frame goes out whole
    assert publish_frame(frame(22), out, {None: start}, start, start, recent, counters, now_ns) == len(links)
    slow = collections.deque([1_200.0] * 20)   # a node slow on every frame is not stopped: it keeps publishing
    step[:] = [1.3]
    start = now_ns()
    assert publish_frame(frame(23), out, {None: start}, start, start, slow, counters, now_ns) == len(links)
