"""Message types of the wire contract (see msgs/README.md for the bytes).

Plain dataclasses over numpy arrays: the codec in msgs/codec.py turns them into msgpack
and back. Field order and names here are the wire names.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Path kinds of ChannelState.kind (uint8 on the wire)
PATH_LOS, PATH_GROUND, PATH_STATIC, PATH_DYNAMIC = 0, 1, 2, 3
PATH_KIND_NAMES = {PATH_LOS: "los", PATH_GROUND: "ground", PATH_STATIC: "static_nlos", PATH_DYNAMIC: "dynamic_nlos"}
# Scatterer classes of ScattererMap.scatterer_class (uint8 on the wire)
SCAT_STATIC, SCAT_DYNAMIC, SCAT_UNKNOWN = 0, 1, 2

SUMMARY_KEYS = ("distance_m", "k_factor_db", "rms_delay_spread_s", "doppler_spread_hz", "path_gain_db")


@dataclass
class Header:
    stamp_ns: int = 0          # sensor time of the data (the scan's stamp; for derived messages, the frame's)
    seq: int = 0               # per-topic sequence number, set by the producer
    frame_id: str = "world"    # coordinate frame of the geometric fields
    pub_time_ns: int = 0       # wall-clock time (time.time_ns) when published; set by the publisher


@dataclass
class Source:
    """One LiDAR scan a derived message came from: lets any subscriber compute end-to-end latency."""
    vehicle: str
    stamp_ns: int
    seq: int
    pub_time_ns: int


@dataclass
class LidarScan:
    header: Header
    vehicle: str
    snapshot: int
    pose: np.ndarray        # float64 [4]: x, y, z, yaw of the sensor in the world frame (m, rad)
    velocity: np.ndarray    # float64 [3]: m/s, world frame
    points: np.ndarray      # float32 [N, 3]: sensor frame, REP 103 (x forward, y left, z up)


@dataclass
class ScattererMap:
    header: Header
    link: str
    tx: str
    rx: str
    density: np.ndarray      # float32 [S, S]: predicted scatterer density (scatterers / m^2) over `box`
    box: np.ndarray          # float64 [4]: xmin, ymin, xmax, ymax (m, in header.frame_id: world or world_yaw/<deg>)
    features: np.ndarray     # float32 [3, G, G]: ScaR input maps (density, max height, position encoding)
    n_valid: int             # LiDAR points left after the ground / height / ellipsoid filters
    tx_pose: np.ndarray      # float64 [4]
    rx_pose: np.ndarray      # float64 [4]
    tx_velocity: np.ndarray  # float64 [3]
    rx_velocity: np.ndarray  # float64 [3]
    scatterers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))  # float32 [K, 3], in header.frame_id
    scatterer_class: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))    # uint8 [K]: SCAT_*
    scatterer_cluster: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # int32 [K]: -1 = none
    sources: list = field(default_factory=list)     # [Source tx, Source rx]
    timings_ms: dict = field(default_factory=dict)  # stage name -> duration in ms


@dataclass
class ChannelState:
    header: Header
    link: str
    tx: str
    rx: str
    delay_s: np.ndarray      # float64 [P]
    gain: np.ndarray         # complex64 [P]: complex path gain (linear amplitude)
    doppler_hz: np.ndarray   # float64 [P]
    kind: np.ndarray         # uint8 [P]: PATH_*
    summary: dict            # SUMMARY_KEYS -> float
    sources: list = field(default_factory=list)
    timings_ms: dict = field(default_factory=dict)


MESSAGE_TYPES = {cls.__name__: cls for cls in (LidarScan, ScattererMap, ChannelState)}
