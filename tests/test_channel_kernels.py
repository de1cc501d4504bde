"""The compiled map tests of the channel model (somv2v/channel/map_kernels.py, issue 13) give
exactly what the numpy forms give: per call on random and real feature maps, and for whole
channel-state sequences of every link of real frames."""
import numpy as np
import pytest

from somv2v.channel import map_kernels
from somv2v.channel import scatterers as sc

pytestmark = pytest.mark.skipif(not map_kernels.warm_up(), reason="numba is not installed")


def random_maps(rng, fill=0.15):
    dens = np.where(rng.random((80, 80)) < fill, rng.random((80, 80)) * 30, 0).astype(np.float32)
    height = np.where(dens > 0, rng.random((80, 80)) * 6, 0).astype(np.float32)
    return np.stack([dens, height, np.zeros((80, 80), np.float32)])


def both(monkeypatch, fn, *args):
    monkeypatch.setattr(map_kernels, "AVAILABLE", True)
    a = fn(*args)
    monkeypatch.setattr(map_kernels, "AVAILABLE", False)
    b = fn(*args)
    monkeypatch.setattr(map_kernels, "AVAILABLE", True)
    return a, b


def test_blockage_and_fallback_equal_numpy_on_random_maps(monkeypatch):
    rng = np.random.default_rng(3)
    n_blocked = 0
    for _ in range(300):
        f = random_maps(rng, rng.uniform(0.01, 0.4))
        x0, y0 = rng.uniform(-80, 0, 2)
        box = np.array([x0, y0, x0 + rng.uniform(5, 140), y0 + rng.uniform(5, 140)])
        tx = np.r_[rng.uniform(box[0], box[2]), rng.uniform(box[1], box[3]), rng.uniform(1, 3)]
        rx = np.r_[rng.uniform(box[0], box[2]), rng.uniform(box[1], box[3]), rng.uniform(1, 3)]
        a, b = both(monkeypatch, sc.los_blocked, f, box, tx, rx)
        assert a == b
        n_blocked += a
        g = np.r_[(tx[:2] + rx[:2]) / 2, 0.0]
        a, b = both(monkeypatch, sc.ground_blocked, f, box, tx, rx, g)
        assert a == b
        for dyn in (False, True):
            (pa, ca), (pb, cb) = both(monkeypatch, sc.fallback_scatterers, f, box, tx, rx, 2.0, 1.8, dyn, 4)
            assert np.array_equal(ca, cb) and np.array_equal(pa, pb)
    assert 30 < n_blocked < 270   # both outcomes were exercised


def test_ties_in_the_fallback_order_go_to_the_lower_cell(monkeypatch):
    f = np.zeros((3, 80, 80), np.float32)
    f[0, 10, 10] = f[0, 10, 70] = f[0, 70, 10] = f[0, 70, 70] = 1.0   # four cells at the same excess
    f[1] = 3.0
    box = np.array([0.0, 0.0, 80.0, 80.0])
    tx, rx = np.array([40.5, 30.5, 1.5]), np.array([40.5, 50.5, 1.5])   # symmetric: equal sums
    (pa, ca), (pb, cb) = both(monkeypatch, sc.fallback_scatterers, f, box, tx, rx, 2.0, 1.8, False, 3)
    assert np.array_equal(ca, cb) and list(ca) == [10 * 80 + 10, 10 * 80 + 70, 70 * 80 + 10]


def test_channel_states_equal_numpy_on_real_frames(monkeypatch):
    from nodes.channel import ChannelBank
    from nodes.lidar_sim import Sim, to_msg
    from nodes.scar import FramePipeline, select_links
    from nodes.scar_model import load_model
    from somv2v.channel.api import ChannelParams
    sim = Sim(vtd="high")
    pipe = FramePipeline(select_links(sim.scenario, "all"), load_model(None, 1), threads=1)
    frames = [pipe.run({s.vehicle: to_msg(s, k) for s in sim.scans(300 + k)}, (300 + k) * 100_000_000)
              for k in range(6)]
    out = {}
    for kernels in (True, False):
        monkeypatch.setattr(map_kernels, "AVAILABLE", kernels)
        bank = ChannelBank(ChannelParams.load("high", None))
        out[kernels] = [bank.update(m)[0] for maps in frames for m in maps]
    for a, b in zip(out[True], out[False]):
        assert a.link == b.link
        assert np.array_equal(a.delay_s, b.delay_s) and np.array_equal(a.gain, b.gain)
        assert np.array_equal(a.doppler_hz, b.doppler_hz) and np.array_equal(a.kind, b.kind)


def test_blobs_equal_scipy_label_on_random_masks():
    from scipy import ndimage
    rng = np.random.default_rng(5)
    for fill in (0.02, 0.1, 0.3, 0.6, 0.95):
        for _ in range(20):
            f = random_maps(rng, fill)
            mask = (f[0] > 0) & (f[1] < 2.0)
            lab, k = ndimage.label(mask, structure=np.ones((3, 3), bool))
            kk, sums = map_kernels.blob_centroid_sums(f[0], f[1], 2.0)
            assert kk == k
            if k:
                ii, jj = np.nonzero(mask)
                l = lab[ii, jj] - 1
                assert np.array_equal(sums[:, 0], np.bincount(l, minlength=k))
                assert np.array_equal(sums[:, 1], np.bincount(l, weights=ii, minlength=k))
                assert np.array_equal(sums[:, 2], np.bincount(l, weights=jj, minlength=k))

