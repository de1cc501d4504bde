"""Small valid messages with deterministic content: for tests, the benchmark and docs."""
from __future__ import annotations

import numpy as np

from .types import ChannelState, Header, LidarScan, ScattererMap, Source


def lidar_scan(vehicle="Car1", seq=0, n_points=1000, stamp_ns=None, seed=0) -> LidarScan:
    rng = np.random.default_rng(seed + seq)
    stamp = seq * 100_000_000 if stamp_ns is None else stamp_ns
    return LidarScan(Header(stamp, seq, vehicle, 0), vehicle, seq,
                     np.array([seq * 1.0, 2.0, 1.8, 0.1]), np.array([10.0, 0.0, 0.0]),
                     rng.normal(0, 10, (n_points, 3)).astype(np.float32))


def scatterer_map(link="Car1-Car2", seq=0, grid=80, cells=10, n_scat=5, seed=0) -> ScattererMap:
    rng = np.random.default_rng(seed + seq)
    tx, rx = link.split("-", 1)
    box = np.array([-50.0, -10.0, 50.0, 10.0])
    # sparse, as ScaR's maps are: one scatterer in ~5 % of the cells, two in ~1 % (a uniform 0-1 / m^2 asked
    # the channel model for ~1,000, which the node's input check now refuses)
    u = rng.random((cells, cells), dtype=np.float32)
    area = (box[2] - box[0]) / cells * (box[3] - box[1]) / cells
    density = (((u > 0.95).astype(np.float32) + (u > 0.99)) / np.float32(area)).astype(np.float32)
    return ScattererMap(Header(seq * 100_000_000, seq, "world", 0), link, tx, rx,
                        density, box,
                        rng.random((3, grid, grid), dtype=np.float32), 1234,
                        np.array([0.0, 0.0, 1.8, 0.0]), np.array([20.0, 0.0, 1.8, 0.0]),
                        np.array([10.0, 0.0, 0.0]), np.array([-10.0, 0.0, 0.0]),
                        rng.random((n_scat, 3), dtype=np.float32), rng.integers(0, 3, n_scat).astype(np.uint8),
                        rng.integers(-1, 4, n_scat).astype(np.int32),
                        [Source(tx, seq * 100_000_000, seq, 1), Source(rx, seq * 100_000_000, seq, 2)],
                        {"features": 1.5, "inference": 3.0})


def channel_state(link="Car1-Car2", seq=0, n_paths=8, seed=0) -> ChannelState:
    rng = np.random.default_rng(seed + seq)
    tx, rx = link.split("-", 1)
    gain = (rng.normal(size=n_paths) + 1j * rng.normal(size=n_paths)).astype(np.complex64) * 1e-4
    return ChannelState(Header(seq * 100_000_000, seq, "world", 0), link, tx, rx,
                        np.sort(rng.random(n_paths)) * 1e-6, gain, rng.normal(0, 500, n_paths),
                        rng.integers(0, 4, n_paths).astype(np.uint8),
                        {"distance_m": 20.0, "k_factor_db": 6.0, "rms_delay_spread_s": 3e-8,
                         "doppler_spread_hz": 400.0, "path_gain_db": -90.0},
                        [Source(tx, seq * 100_000_000, seq, 1), Source(rx, seq * 100_000_000, seq, 2)],
                        {"features": 1.0, "inference": 2.0, "channel": 3.0})
