"""The batched channel model (somv2v/channel/batch.py, issue 13) gives exactly what the per-link model
gives: every field of every link's ChannelResult, bit for bit, over whole sequences of real frames of
the crossroad's 18 links (births and deaths of scatterers, blocked LoS, fallback paths, time-consistent
or not, a link reset mid-sequence, a link without a frame, a bad input on one link), on the compiled
and on the numpy path, and with parameters that take the other branches (DBSCAN with border points,
LiDAR placement, unknown scatterers left out)."""
import dataclasses

import numpy as np
import pytest

from somv2v.channel import map_kernels
from somv2v.channel.api import ChannelParams, LinkChannel, pair_seed
from somv2v.channel.batch import ChannelBatch, update_links
from somv2v.channel.errors import ChannelInputError

FIELDS = ("delay_s", "gain", "doppler_hz", "kind", "born_s", "scatterers", "scatterer_class", "scatterer_cluster")
N_FRAMES = 30


@pytest.fixture(scope="module")
def frames():
    """ScattererMaps of 30 real frames (the simulator's LiDAR through the shipped ScaR)."""
    from nodes.lidar_sim import Sim, to_msg
    from nodes.scar import FramePipeline, select_links
    from nodes.scar_model import load_model
    sim = Sim(vtd="high")
    pipe = FramePipeline(select_links(sim.scenario, "all"), load_model(None, 1), threads=1)
    return [pipe.run({s.vehicle: to_msg(s, k) for s in sim.scans(300 + k)}, (300 + k) * 100_000_000)
            for k in range(N_FRAMES)]


def args(m, density_scale=1.0):
    return (m.header.stamp_ns / 1e9, m.density * density_scale, m.box, m.features, m.tx_pose[:3], m.rx_pose[:3], m.tx_velocity,
            m.rx_velocity)


def same(a, b) -> bool:
    if not all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS):
        return False
    return a.t_s == b.t_s and a.summary == b.summary and a.vartheta == b.vartheta


def channels(params, maps, consistent, seeds=None):
    return [LinkChannel(params, seed=pair_seed(0, m.tx, m.rx) if seeds is None else s, consistent=consistent)
            for m, s in zip(maps, seeds or [None] * len(maps))]


def run_both(frames, params, consistent, events=True, density_scale=1.0):
    """Both models over the frames; with events: link 4 reset at frame 10, link 7 without a frame at
    frames 5-7, a NaN density on link 2 at frame 12, link 9's time going back at frame 15, link 1's
    LiDAR heights halved at frames 8-9 (its reverse link 0 keeps the scar maps)."""
    one = channels(params, frames[0], consistent)
    batch = ChannelBatch(channels(params, frames[0], consistent))
    stats = {"compared": 0, "blocked": 0, "fallback": 0, "births": 0, "deaths": 0, "errors": 0}
    prev_ids = [None] * len(one)
    for k, maps in enumerate(frames):
        inputs = [args(m, density_scale) for m in maps]
        if events:
            if k == 10:
                one[4].reset()
                batch.channels[4].reset()
            if 5 <= k <= 7:
                inputs[7] = None
            if k == 12:
                inputs[2] = (inputs[2][0], np.full((10, 10), np.nan), *inputs[2][2:])
            if k == 15:
                inputs[9] = (inputs[9][0] - 0.5, *inputs[9][1:])
            if k in (8, 9):   # Car2-Car1 sees other maps than Car1-Car2 (their trackers must part)
                f = inputs[1][3].copy()
                f[1] = np.where(f[1] > 0, f[1] * np.float32(0.5), 0)
                inputs[1] = (*inputs[1][:3], f, *inputs[1][4:])
        got = batch.update(inputs)
        for i, (ch, x) in enumerate(zip(one, inputs)):
            if x is None:
                assert got[i] is None
                continue
            try:
                want = ch.update(*x)
            except ChannelInputError as exc:
                assert isinstance(got[i], ChannelInputError) and str(got[i]) == str(exc)
                stats["errors"] += 1
                continue
            assert same(want, got[i]), (k, maps[i].link)
            stats["compared"] += 1
            stats["blocked"] += bool(want.summary["los_blocked"])
            stats["fallback"] += bool(np.any(np.isneginf(want.born_s[want.kind >= 2])))
            ids = set(ch.ids.tolist())
            if prev_ids[i] is not None:
                stats["births"] += len(ids - prev_ids[i])
                stats["deaths"] += len(prev_ids[i] - ids)
            prev_ids[i] = ids
        for a, b in zip(one, batch.channels):   # and the states the next frame starts from
            assert np.array_equal(a.pos, b.pos) and np.array_equal(a.vel, b.vel) and np.array_equal(a.ids, b.ids)
            ta, tb = a.tracker, b.tracker
            assert np.array_equal(ta.centroids, tb.centroids) and np.array_equal(ta.velocities, tb.velocities)
            assert np.array_equal(ta.tracked, tb.tracked) and ta._tracks == tb._tracks
    return stats


@pytest.mark.parametrize("kernels", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("consistent", [True, False])
def test_batch_equals_the_per_link_model_on_real_frames(frames, monkeypatch, consistent, kernels):
    if kernels and not map_kernels.warm_up():
        pytest.skip("numba is not installed")
    monkeypatch.setattr(map_kernels, "AVAILABLE", kernels)
    stats = run_both(frames, ChannelParams.load("high", None), consistent)
    # the sequence exercised what it should
    assert stats["errors"] == 2 and stats["compared"] == N_FRAMES * 18 - 3 - 2, stats
    assert stats["blocked"] > 0 and stats["fallback"] > 0, stats
    if consistent:
        assert stats["births"] > 0 and stats["deaths"] > 0, stats


@pytest.mark.parametrize("change", [{"dbscan_min_samples": 3}, {"placement": "lidar"},
                                    {"unknown_as_static": False}, {"los_blockage": False},
                                    {"fallback_scatterers": 9}, {"fallback_scatterers": 0},
                                    {"dbscan_eps_cells": 3.0}, {"density_scale": 4.0}],
                         ids=lambda c: next(iter(c)))
def test_batch_equals_the_per_link_model_with_other_parameters(frames, change):
    change = dict(change)
    scale = change.pop("density_scale", 1.0)   # four times the recognised scatterers: more clusters and twins
    p = dataclasses.replace(ChannelParams.load("high", None), **change)
    stats = run_both(frames[:12], p, True, events=False, density_scale=scale)
    assert stats["compared"] == 12 * 18


def test_the_comparison_sees_mixed_rng_streams(frames):
    """The test above can fail: a batch whose links draw from each other's streams (seeds rotated by
    one link) differs from the per-link model on real frames."""
    p = ChannelParams.load("high", None)
    seeds = [pair_seed(0, m.tx, m.rx) for m in frames[0]]
    one = channels(p, frames[0], True, seeds)
    batch = ChannelBatch(channels(p, frames[0], True, seeds[1:] + seeds[:1]))
    differ = 0
    for maps in frames[:5]:
        for ch, m, r in zip(one, maps, batch.update([args(m) for m in maps])):
            differ += not same(ch.update(*args(m)), r)
    assert differ > 0


def test_a_link_listed_twice_is_updated_in_order(frames):
    p = ChannelParams.load("high", None)
    m0, m1 = frames[0][3], frames[1][3]
    a, b = LinkChannel(p, seed=5), LinkChannel(p, seed=5)
    want = [a.update(*args(m0)), a.update(*args(m1))]
    other = LinkChannel(p, seed=6)
    got = update_links([(b, args(m0)), (other, args(frames[0][4])), (b, args(m1))])
    assert same(want[0], got[0]) and same(want[1], got[2])
    assert same(LinkChannel(p, seed=6).update(*args(frames[0][4])), got[1])


def test_the_node_bank_batches_and_skips_only_the_bad_link(frames):
    """ChannelBank.update_many (the node's path) equals ChannelBank.update map by map; a map whose
    time went back fails for its link only, which restarts, and the others are unaffected."""
    from nodes.channel import ChannelBank
    p = ChannelParams.load("high", None)
    one, many = ChannelBank(p), ChannelBank(p)
    for k, maps in enumerate(frames[:8]):
        maps = list(maps)
        if k == 4:   # link 0's time goes back: the bank restarts that link (as per link)
            import copy
            maps[0] = copy.deepcopy(maps[0])
            maps[0].header.stamp_ns -= 300_000_000
        got = many.update_many(maps)
        for m, r in zip(maps, got):
            s, sc = one.update(m)
            assert np.array_equal(s.delay_s, r[0].delay_s) and np.array_equal(s.gain, r[0].gain)
            assert np.array_equal(sc.scatterers, r[1].scatterers) and s.summary == r[0].summary


def test_the_gate_skips_a_bad_map_of_one_link_and_batches_the_others(frames):
    """The node's boundary (MapGate.process_many, all maps of a poll in one batch): a map with a NaN
    density is counted and skipped, the other 17 links get exactly what map-by-map processing gives."""
    import copy

    import msgs
    from nodes.channel import ChannelBank, MapGate
    p = ChannelParams.load("high", None)
    one, many = MapGate(ChannelBank(p), {}), MapGate(ChannelBank(p), {})
    for k, maps in enumerate(frames[:4]):
        maps = [msgs.decode(msgs.encode(m)) for m in maps]
        if k == 2:
            maps[5] = copy.deepcopy(maps[5])
            maps[5].density[3, 3] = np.nan
        items = [(f"/links/{m.link}/density", m) for m in maps]
        got = many.process_many(items)
        want = [r for t, m in items for r in one.process(t, m)]
        assert len(got) == len(want) == (17 if k == 2 else 18)
        for (s1, c1), (s2, c2) in zip(want, got):
            assert s1.link == s2.link and np.array_equal(s1.delay_s, s2.delay_s) and np.array_equal(s1.gain, s2.gain)
            assert s1.summary == s2.summary and np.array_equal(c1.scatterers, c2.scatterers)
    assert many.counters["rejected"] == one.counters["rejected"] == 1


def test_the_vectorised_los_and_ground_equal_cir_on_random_geometry():
    """The batch's LoS / ground-reflection geometry (one numpy pass for all links) equals cir.los and
    cir.ground bit for bit, antennas below the ground clamp and coincident antennas included."""
    from types import SimpleNamespace

    from somv2v.channel import cir
    from somv2v.channel.batch import _los_ground
    rng = np.random.default_rng(0)
    lam = 299_792_458.0 / 28e9
    sts = [SimpleNamespace(tx=rng.normal(0, 50, 3) * [1, 1, 0.05], rx=rng.normal(0, 50, 3) * [1, 1, 0.05],
                           vt=rng.normal(0, 10, 3), vr=rng.normal(0, 10, 3)) for _ in range(3000)]
    sts[0].rx = sts[0].tx.copy()
    los, ground = _los_ground(sts, lam)
    for st, lo, gr in zip(sts, los, ground):
        assert tuple(cir.los(st.tx, st.rx, st.vt, st.vr, lam)) == lo
        tau, fd, g = cir.ground(st.tx, st.rx, st.vt, st.vr, lam)
        assert (tau, fd) == gr[:2] and np.array_equal(g, gr[2])
