"""scar's street-aligned frame (issue 10: layouts whose streets do not run along the world axes).

ScaR was trained on streets along its grid; on the same crossroad turned by 37 degrees it predicted about half
the scatterers a link (and 0.8 against 8.5 in the channel review of the 31st session). scar now estimates the
streets' direction from the facades and computes the maps in the world turned by it (msgs/frames.py). These
tests turn real simulated frames of the crossroad and require the maps of the unturned world back, and require
the axis-aligned worlds to stay exactly in the world frame (the maps the model was trained and scored on).
"""
import copy
import math

import numpy as np
import pytest

import msgs
from msgs.frames import frame_yaw_deg, from_world_xy, rotated_frame_id, to_world_xy
from somv2v.scar import street_frame as sf


def turn_scan(scan, deg: float):
    """The scan of the same sweep in the world turned by ``deg`` about the origin (sensor-frame points unchanged)."""
    s = copy.deepcopy(scan)
    r = math.radians(deg)
    c, si = math.cos(r), math.sin(r)
    x, y = float(s.pose[0]), float(s.pose[1])
    s.pose = np.array([c * x - si * y, si * x + c * y, s.pose[2], s.pose[3] + r])
    vx, vy = float(s.velocity[0]), float(s.velocity[1])
    s.velocity = np.array([c * vx - si * vy, si * vx + c * vy, s.velocity[2]])
    return s


def _Cloud(p):
    """A cloud of these points as StreetFrame reads them (the node's VehicleCloud, no height filter)."""
    from somv2v.scar.features import VehicleCloud
    return VehicleCloud(p, filtered=True)


def manhattan(deg: float, seed: int = 0, clutter: int = 600):
    """Facades of a crossroad (walls along x and y, 3-8 m high) turned by ``deg``, with isotropic clutter."""
    rng = np.random.default_rng(seed)
    walls = []
    for off in (-12.0, 12.0):
        t = rng.uniform(-60, 60, 1500)
        walls += [np.c_[t, np.full_like(t, off) + rng.normal(0, 0.05, t.size)],
                  np.c_[np.full_like(t, off) + rng.normal(0, 0.05, t.size), t]]
    xy = np.concatenate(walls + [rng.uniform(-60, 60, (clutter, 2))])
    xy = to_world_xy(xy, deg)
    return _Cloud(np.c_[xy, rng.uniform(3.0, 8.0, len(xy))])


@pytest.mark.parametrize("deg", [0.0, 10.0, 37.0, -30.0, 44.9, 89.0, 123.4])
def test_the_estimate_finds_the_streets_direction(deg):
    yaw, gain, ratio = sf.estimate(*sf.tall_points([manhattan(deg)]))
    want = (deg + 45.0) % 90.0 - 45.0
    assert abs((yaw - want + 45.0) % 90.0 - 45.0) <= 0.05 + 1e-9
    assert ratio >= sf.MIN_PEAK_RATIO
    assert (gain > sf.SWITCH_GAIN) == (abs(want) > 0.5)


def test_a_scene_without_a_direction_keeps_the_world_frame():
    rng = np.random.default_rng(3)
    r, a = 60 * np.sqrt(rng.random(4000)), rng.uniform(0, 2 * np.pi, 4000)
    cloud = _Cloud(np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(3, 8, 4000)])
    frame = sf.StreetFrame()
    assert frame.due() and not frame.update([cloud])
    assert frame.yaw_deg == 0.0 and frame.frame_id == "world"
    # and too few points above the cars: no estimate at all
    few = _Cloud(np.c_[rng.uniform(-5, 5, (50, 2)), np.full(50, 4.0)])
    assert sf.estimate(*sf.tall_points([few])) is None


def test_the_frame_is_held_and_moves_only_for_a_clear_gain():
    frame = sf.StreetFrame(every=3)
    assert [frame.due() for _ in range(7)] == [True, False, False, True, False, False, True]
    staggered = sf.StreetFrame(every=3, phase=1)   # the pairs of a node re-estimate in turn
    assert [staggered.due() for _ in range(7)] == [True, False, True, False, False, True, False]
    frame = sf.StreetFrame()
    assert frame.update([manhattan(37.0)]) and frame.yaw_deg == 37.0 and frame.frame_id == "world_yaw/37.000"
    # the same streets again: nothing to gain, the frame stays; streets 0.3 degrees off: not worth a new frame
    assert not frame.update([manhattan(37.0, seed=1)]) and not frame.update([manhattan(37.3)])
    assert frame.yaw_deg == 37.0
    # streets at another angle (the car turned into another street): the frame follows
    assert frame.update([manhattan(-20.0)]) and frame.yaw_deg == -20.0 and frame.changes == 2
    assert sf.StreetFrame("off").due() is False
    fixed = sf.StreetFrame(102.34567)
    assert fixed.yaw_deg == 12.346 and not fixed.due()
    p = fixed.pose(np.array([10.0, 0.0, 1.8, 0.5]))
    assert np.allclose(to_world_xy(p[:2], 12.346), [10.0, 0.0]) and math.isclose(p[3], 0.5 - math.radians(12.346))


def test_the_compiled_scores_equal_numpys():
    pytest.importorskip("numba")
    c = manhattan(21.0, seed=5)
    x, y = sf.tall_points([c])
    th = np.radians(np.arange(-45.0, 45.0, 1.0))
    a, b = np.empty(len(th)), np.empty(len(th))
    sf._scores_py(x, y, np.cos(th), np.sin(th), 0.5, a)
    assert sf.warm_up()
    sf._scores(x, y, np.cos(th), np.sin(th), 0.5, b)
    assert sf.AVAILABLE and sf._scores is not sf._scores_py and np.array_equal(a, b)


def test_frame_ids_round_trip_and_odd_ones_are_not_guessed():
    assert rotated_frame_id(0.0) == "world" and frame_yaw_deg("world") == 0.0
    assert frame_yaw_deg(rotated_frame_id(-37.1234)) == -37.123
    for odd in ("Car1", "world_yaw/", "world_yaw/abc", "world_yaw/nan", "world_yaw/1e9", "", "world_yaw/inf",
                "world_yaw/1e400", "world_yaw/1_0", "world_yaw/ 37", "world_yaw/400.0"):   # (float() took 1_0, " 37")
        assert frame_yaw_deg(odd) is None, odd
    assert frame_yaw_deg("world_yaw/-0.000") == 0.0 and frame_yaw_deg("world_yaw/12") == 12.0
    p = np.array([[10.0, -3.0, 2.0]])
    assert np.allclose(from_world_xy(to_world_xy(p, 37.0), 37.0), p)
    assert np.allclose(to_world_xy([[1.0, 0.0]], 90.0), [[0.0, 1.0]])


def test_align_parameter_values():
    assert sf.parse_align("streets") == "streets" and sf.parse_align("off") == "off" and sf.parse_align(15) == 15.0
    # a launch file's `align: off` is YAML 1.1's false (a bench run with --scar align:=off stopped on it)
    assert sf.parse_align(False) == "off" and sf.parse_align(True) == "streets"
    for bad in ("sideways", float("nan"), 1000.0, None, "37"):
        with pytest.raises(ValueError, match="align"):
            sf.parse_align(bad)


# --- real simulated frames of the crossroad, turned -------------------------------------------------------------

@pytest.fixture(scope="module")
def crossroad():
    from nodes.lidar_sim import Sim, to_msg
    from nodes.scar import select_links
    from nodes.scar_model import load_model
    from somv2v.world.scenario import load_scenario
    sim = Sim(vtd="high")
    frames = [{s.vehicle: to_msg(s, 0) for s in sim.scans(k)} for k in (1, 700, 1400)]
    return frames, select_links(load_scenario(None), "all"), load_model(None, 1)


def _run(crossroad, deg, align):
    """The maps of the three frames, after one frame that settles the street frames (the estimates run after a
    frame's maps, so a turned world's first frame is in the world frame: test_a_turned_worlds_first_frame...)."""
    from nodes.scar import FramePipeline
    frames, links, model = crossroad
    pipe = FramePipeline(links, model, threads=1, align=align)
    turned = [{v: turn_scan(s, deg) if deg else s for v, s in f.items()} for f in frames]
    pipe.run(turned[0], 0)
    pipe.finish_frame()
    out = []
    for k, f in enumerate(turned):
        out.append(pipe.run(f, k + 1))
        pipe.finish_frame()
    return out


def _counts(maps):
    return np.array([[float(np.round(m.density * (m.box[2] - m.box[0]) * (m.box[3] - m.box[1]) / m.density.size).sum())
                      for m in frame] for frame in maps])


def test_the_axis_aligned_crossroad_stays_in_the_world_frame_bit_for_bit(crossroad):
    on, off = _run(crossroad, 0.0, "streets"), _run(crossroad, 0.0, "off")
    for fa, fb in zip(on, off):
        for a, b in zip(fa, fb):
            assert a.header.frame_id == "world" and b.header.frame_id == "world"
            assert np.array_equal(a.density, b.density) and np.array_equal(a.features, b.features)
            assert np.array_equal(a.box, b.box) and np.array_equal(a.tx_pose, b.tx_pose)


@pytest.mark.parametrize("deg", [37.0, -20.0])
def test_a_turned_crossroad_gives_the_maps_of_the_unturned_one(crossroad, deg):
    want = _run(crossroad, 0.0, "streets")
    got = _run(crossroad, deg, "streets")
    exact = 0
    for fa, fb in zip(got, want):
        for a, b in zip(fa, fb):
            yaw = frame_yaw_deg(a.header.frame_id)
            assert abs(yaw - deg) <= 0.3   # each pair's own estimate, from its two clouds
            # the map's poses and velocities are the world's, given in the frame its header names
            assert np.allclose(to_world_xy(a.tx_pose[:2], yaw), to_world_xy(b.tx_pose[:2], deg), atol=1e-6)
            assert np.allclose(to_world_xy(a.rx_velocity, yaw), to_world_xy(b.rx_velocity, deg), atol=1e-9)
            assert math.isclose(a.tx_pose[3] + math.radians(yaw), b.tx_pose[3] + math.radians(deg), abs_tol=1e-9)
            if yaw == deg:   # the frame of the unturned world exactly: the same box, the same maps (to rounding)
                exact += 1
                assert np.allclose(a.box, b.box, atol=1e-6)
                # float rounding of the turn may move a point across a cell edge: features equal almost everywhere
                assert np.mean(a.features != b.features) < 1e-3
    assert exact >= 0.5 * sum(len(f) for f in got)
    # a pair whose estimate is 0.05 degrees off has its cell edges a few cm away, and ScaR's counts near the
    # occupancy cut move with them (as from one frame to the next): the frame's counts agree, not each link's
    # (on the project machine: 366 against 366 scatterers, 6.6 % of them moved between links)
    cg, cw = _counts(got), _counts(want)
    assert abs(cg.sum() - cw.sum()) <= 0.05 * cw.sum() and np.abs(cg - cw).sum() <= 0.15 * cw.sum()
    # the test can fail: in the world frame the turned crossroad's maps are other maps (214 / 230 scatterers)
    off = _counts(_run(crossroad, deg, "off"))
    assert off.sum() < 0.8 * cw.sum() and np.abs(off - cw).sum() > 0.3 * cw.sum()


def test_the_channel_of_a_turned_crossroad_is_the_unturned_ones(crossroad):
    """Through runtime.offline (scar + channel, as live): the channel does not depend on the frame. The turned
    world's maps are computed in the frame of the unturned one exactly (align = the turn), so that only the frame
    differs; with the estimated frames each pair is within a fraction of a degree of it."""
    from runtime.offline import process_scans
    frames, links, _ = crossroad
    names = [l[0] for l in links]

    def states(deg, align):
        scans = [turn_scan(s, deg) if deg else s for f in frames for s in f.values()]
        out = {}
        for topic, m in process_scans(scans, names, align=align):
            if topic.endswith("/channel"):
                out[(m.link, m.header.stamp_ns)] = m.summary
            elif topic.endswith("/scatterers") and deg and m.header.stamp_ns != first:
                assert abs(frame_yaw_deg(m.header.frame_id) - deg) <= 0.3   # from the second frame on
        return out
    first = min(s.header.stamp_ns for f in frames for s in f.values())
    assert len(states(37.0, "streets")) == 3 * len(names)
    a, b = states(37.0, 37.0), states(0.0, "streets")
    assert a.keys() == b.keys() and len(a) == 3 * len(names)
    ds = np.array([[a[k]["rms_delay_spread_s"], b[k]["rms_delay_spread_s"]] for k in a])
    close = np.isclose(ds[:, 0], ds[:, 1], rtol=1e-3, atol=1e-12)
    assert close.mean() >= 0.9, ds[~close]


def test_channel_starts_a_link_afresh_when_its_maps_change_frame(monkeypatch):
    """A frame change resets the link (its time-consistent state is in the old frame) and is not a pose jump, though
    the same place has other coordinates in the new frame; "world" and "world_yaw/-0.000" are one frame."""
    from nodes.channel import ChannelBank, MapGate
    from somv2v.channel.api import ChannelParams, LinkChannel
    resets = []
    real_reset = LinkChannel.reset
    monkeypatch.setattr(LinkChannel, "reset", lambda self: (resets.append(1), real_reset(self)))
    bank = ChannelBank(ChannelParams.load("high"))
    counters = {}
    gate = MapGate(bank, counters)
    from msgs.examples import scatterer_map
    m = scatterer_map()
    m.tx_pose[:], m.rx_pose[:] = [400.0, 0.0, 1.8, 0.0], [420.0, 0.0, 1.8, 0.0]   # 400 m from the origin
    t0 = m.header.stamp_ns
    out = []
    frames = ("world", "world_yaw/-0.000", "world", "world_yaw/10.000", "world_yaw/10.000")
    for k, frame in enumerate(frames):
        mk = copy.deepcopy(m)
        mk.header.stamp_ns = t0 + k * 100_000_000
        mk.header.frame_id = frame
        yaw = frame_yaw_deg(frame)
        for p in (mk.tx_pose, mk.rx_pose):   # the same places, in the map's frame: 70 m away in the turned one
            p[:2] = from_world_xy(p[:2], yaw)
        mk.sources = [msgs.Source(mk.tx, mk.header.stamp_ns, k, 0), msgs.Source(mk.rx, mk.header.stamp_ns, k, 0)]
        n = len(resets)
        out += gate.process(f"/links/{mk.link}/density", mk)
        assert (len(resets) > n) == (k == 3), (k, frame)   # reset exactly when the frame changed
    assert len(out) == len(frames)
    assert bank.frame_changes == 1 and counters["frame_changes"] == 1 and counters.get("pose_jumps", 0) == 0
    assert [s.header.frame_id for _, s in out] == list(frames)


def test_the_view_places_a_turned_map_by_its_frame(tmp_path, crossroad):
    """`bag export --foxglove`: a map in a street frame is drawn in that frame, with the transform world -> frame
    beside it (Foxglove places it), and the figure turns it back into the world."""
    pytest.importorskip("foxglove")
    from runtime.bag import BagWriter
    from runtime.bag_export import export_foxglove
    from runtime.offline import process_scans
    from somv2v.view.decode import read_mcap
    from somv2v.view.figure import render
    frames = crossroad[0]

    def export(deg, name):
        scans = [turn_scan(s, deg) if deg else s for f in frames for v, s in f.items() if v in ("Car1", "Car2")]
        with BagWriter(tmp_path / f"{name}.mcap") as w:
            for t, m in process_scans(scans, ["Car1-Car2"]):
                w.write_message(t, m)
        export_foxglove(tmp_path / f"{name}.mcap", tmp_path / f"{name}_view.mcap")
        got = {}
        for topic, _, t, m in read_mcap(tmp_path / f"{name}_view.mcap"):
            got.setdefault(topic, []).append(m)
        return got
    turned, plain = export(37.0, "turned"), export(0.0, "plain")
    # a frame with cells, after the first (a turned world's first frame is in the world frame)
    k = 1 + int(np.argmax([len(m.entities[0].cubes) for m in plain["/links/Car1-Car2/scene"][1:]]))
    scene_t, scene_p = turned["/links/Car1-Car2/scene"][k], plain["/links/Car1-Car2/scene"][k]
    assert {e.frame_id for e in scene_t.entities} == {"world_yaw/37.000"}
    assert {e.frame_id for e in scene_p.entities} == {"world"}
    tf = [tr for m in turned["/tf"] for tr in m.transforms if tr.child_frame_id == "world_yaw/37.000"]
    assert tf and tf[-1].parent_frame_id == "world"
    assert math.isclose(2 * math.degrees(math.atan2(tf[-1].rotation.z, tf[-1].rotation.w)), 37.0, abs_tol=1e-9)
    cubes = [[(c.pose.position.x, c.pose.position.y) for c in e.cubes] for e in (scene_t.entities[0],
                                                                                scene_p.entities[0])]
    assert len(cubes[0]) == len(cubes[1]) > 0 and np.allclose(cubes[0], cubes[1], atol=1e-4)
    assert render(tmp_path / "turned_view.mcap", tmp_path / "turned.png", "Car1-Car2").stat().st_size > 20_000
    # the figure's way back into the world, by the exported transform: the turned map's cells land where the
    # unturned world's cells turned by 37 degrees are (a review: a sign error there passed every test)
    from somv2v.view.figure import _quat_yaw, frame_to_world
    tfd = {tr.child_frame_id: (tr.translation.x, tr.translation.y, tr.translation.z, _quat_yaw(tr.rotation))
           for m in turned["/tf"] for tr in m.transforms}
    assert np.allclose(frame_to_world(tfd, "world_yaw/37.000")(cubes[0]), to_world_xy(np.array(cubes[1]), 37.0),
                       atol=1e-3)
    assert np.allclose(frame_to_world(tfd, "world")(cubes[1]), cubes[1])
    # and the ROS 2 export carries the frame and its transform (RViz places the map by /tf)
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    from runtime.bag_export import export_ros2
    export_ros2(tmp_path / "turned.mcap", tmp_path / "turned_ros2")
    frames_tf, maps, ros_yaws = [], [], []
    with AnyReader([tmp_path / "turned_ros2"]) as r:
        for c, _, raw in r.messages():
            if c.topic == "/tf":
                trs = r.deserialize(raw, c.msgtype).transforms
                frames_tf += [(tr.header.frame_id, tr.child_frame_id) for tr in trs]
                ros_yaws += [2 * math.degrees(math.atan2(tr.transform.rotation.z, tr.transform.rotation.w))
                             for tr in trs if tr.child_frame_id.startswith("world_yaw/")]
            elif c.topic == "/links/Car1-Car2/density":
                maps.append(r.deserialize(raw, c.msgtype).header.frame_id)
    assert ("world", "world_yaw/37.000") in frames_tf and maps[1:] == ["world_yaw/37.000"] * (len(maps) - 1)
    assert all(math.isclose(y, 37.0, abs_tol=1e-9) for y in ros_yaws)   # the turn's sign (a review: unchecked)


def test_a_turned_worlds_first_frame_is_in_the_world_frame_and_the_next_in_its_streets(crossroad):
    """Every estimate runs after a frame's maps are out (finish_frame, off the frame's critical path: issue 13), the
    first one too, so the first frame of a turned world is in the world frame and the second in the streets'."""
    from nodes.scar import FramePipeline
    frames, links, model = crossroad
    pipe = FramePipeline(links, model, threads=1)
    ids = []
    for k in range(3):
        maps = pipe.run({v: turn_scan(s, 37.0) for v, s in frames[0].items()}, k + 1)
        pipe.finish_frame()
        ids.append({m.header.frame_id for m in maps})
    assert ids[0] == {"world"} and all(abs(frame_yaw_deg(i) - 37.0) <= 0.3 for i in ids[1] | ids[2])
    assert ids[1] == ids[2]
    # without finish_frame (a caller that never calls it), the next run does what the last left, before its maps
    pipe2 = FramePipeline(links, model, threads=1)
    pipe2.run({v: turn_scan(s, 37.0) for v, s in frames[0].items()}, 1)
    again = pipe2.run({v: turn_scan(s, 37.0) for v, s in frames[0].items()}, 2)
    assert {m.header.frame_id for m in again} == ids[1]


def test_a_pairs_frame_follows_its_streets_from_the_frame_after_a_re_estimate(crossroad):
    """Re-estimates run after a frame's maps (finish_frame, off the critical path) and take effect from the next
    frame. Here the world turns under a running pipeline."""
    from nodes.scar import FramePipeline
    from somv2v.scar.street_frame import EVERY_FRAMES
    frames, _, model = crossroad
    pipe = FramePipeline([("Car1-Car2", "Car1", "Car2"), ("Car2-Car1", "Car2", "Car1")], model, threads=1)
    f = {v: frames[1][v] for v in ("Car1", "Car2")}
    ids = []
    for k in range(2 * EVERY_FRAMES + 2):
        deg = 0.0 if k < 3 else 37.0
        maps = pipe.run({v: turn_scan(s, deg) for v, s in f.items()}, k + 1)
        pipe.finish_frame()
        assert len({m.header.frame_id for m in maps}) == 1   # both directions in the pair's one frame
        ids.append(maps[0].header.frame_id)
    switched = ids.index(next(i for i in ids if i != "world"))
    assert ids[:3] == ["world"] * 3 and 3 < switched <= EVERY_FRAMES + 1
    assert abs(frame_yaw_deg(ids[-1]) - 37.0) <= 0.3 and len(set(ids[switched:])) == 1


def test_a_pairs_frame_is_the_same_in_a_sharded_worker(crossroad):
    """The re-estimates' turn comes from the pair's names alone: a worker with fewer pairs re-estimates a pair on the
    same frames as one worker with all of them (it had been the pair's place among the worker's pairs: a review)."""
    from nodes.scar import FramePipeline
    _, links, model = crossroad
    one = FramePipeline(links, model, threads=1)
    shard = FramePipeline([l for l in links if "Car3" in l[0]], model, threads=1)
    one.frame_of("Car1", "Car2")   # one worker meets other pairs first
    for tx, rx in (("Car1", "Car3"), ("Car6", "Car3")):
        assert one.frame_of(tx, rx).phase == shard.frame_of(tx, rx).phase
    assert {one.frame_of(*p).phase % sf.EVERY_FRAMES for p in (("Car1", "Car2"), ("Car4", "Car5"), ("Car2", "Car5"))} \
        != {0}   # and the pairs do not all re-estimate on one frame


def test_far_from_the_origin_a_pair_keeps_the_world_frame(crossroad):
    """Turned about the origin, a coordinate grows by up to sqrt(2): a pair beyond MAX_TURN_M keeps the world frame
    so that its poses and box stay within the maps' 10 km limit (a review: a pose at 8 km, turned by 44 degrees,
    was 11.3 km out and the map withheld)."""
    from nodes.scar import FramePipeline
    frames, _, model = crossroad
    f = {v: turn_scan(frames[0][v], 37.0) for v in ("Car1", "Car2")}
    far = {}
    for v, s in f.items():
        far[v] = copy.deepcopy(s)
        far[v].pose[:2] += [sf.MAX_TURN_M + 500.0, 0.0]
    for scans, want in ((f, True), (far, False)):
        pipe = FramePipeline([("Car1-Car2", "Car1", "Car2")], model, threads=1)
        for k in range(2):
            maps = pipe.run(scans, k + 1)
            pipe.finish_frame()
        assert (maps[0].header.frame_id != "world") == want
    pipe.reset_frames()
    assert pipe.frames == {} and pipe.deferred is None


def test_a_time_jump_makes_scar_forget_its_street_frames():
    """A restarted source or a new bag may be another world: the node's ScanGate calls on_jump (the node passes
    FramePipeline.reset_frames) on a confirmed jump back. Before, a looped bag kept its frames (a review), so
    each pass gave other maps (its first frame, and where the re-estimates fell)."""
    from msgs import examples
    from nodes.scar import FrameAssembler, ScanGate
    from somv2v.input_guard import StampGuard
    from tests.test_input_guard import FakeClock
    clock = FakeClock()
    asm = FrameAssembler(["Car1", "Car2"], 0.05, StampGuard(clock=clock))
    gate = ScanGate(asm, {})
    jumps = []
    gate.on_jump = lambda: jumps.append(clock.t)
    for seq in range(100, 104):
        clock.t += 0.1
        for v in ("Car1", "Car2"):
            assert gate.offer(f"/{v}/lidar", examples.lidar_scan(v, seq=seq, n_points=20), clock.t)
        asm.ready(clock.t)
    assert jumps == []
    clock.t += 0.3   # the bag looped: its stamps start again
    for v in ("Car1", "Car2"):
        gate.offer(f"/{v}/lidar", examples.lidar_scan(v, seq=0, n_points=20), clock.t)
    assert len(jumps) == 1 and gate.counters["time_jumps"] == 1
