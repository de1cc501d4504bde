"""A 16-channel spinning LiDAR simulated by ray casting the scene meshes (Embree).

The default matches SynthSoM's vehicle LiDAR as DESIGN.md gives it: 16 channels over
+15 deg ... -25 deg, 10 Hz, 240,000 points/s (24,000 rays per sweep), plus Gaussian range
noise and a maximum range. Points come out in the sensor frame (REP 103: x forward,
y left, z up) with the sensor's world pose and velocity attached, as a driver publishes.
Rays that would hit the ego vehicle return nothing (a driver's self-filter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # only a type here: the scene (trimesh, 0.8 s to import) is not needed for sensor_to_world,
    from somv2v.world.scene import World  # which a respawning scar node calls before its first frame


class EmbreeCaster:
    """First-hit ray casting on a triangle mesh with Embree (embreex), no trimesh overhead.

    Embree returns the hit distance directly, so hit points are origin + t * direction; the
    trimesh wrapper recomputes them by plane intersection, which cost more than the cast.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=np.asarray(vertices, np.float32),
                     indices=np.asarray(faces, np.int32))

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(triangle index or -1, distance) per ray; directions must be unit vectors."""
        r = self.scene.run(np.ascontiguousarray(origins, np.float32), np.ascontiguousarray(directions, np.float32),
                           output=1)
        return r["primID"].astype(np.int64), r["tfar"].astype(np.float64)


@dataclass(frozen=True)
class LidarConfig:
    channels: int = 16
    points_per_sweep: int = 24_000
    fov_up_deg: float = 15.0
    fov_down_deg: float = -25.0
    max_range_m: float = 120.0
    min_range_m: float = 0.5
    range_noise_std_m: float = 0.02
    rate_hz: float = 10.0

    def directions(self) -> np.ndarray:
        """Unit ray directions in the sensor frame, ring-major: [channels * n_azimuth, 3]."""
        n_az = self.points_per_sweep // self.channels
        el = np.radians(np.linspace(self.fov_down_deg, self.fov_up_deg, self.channels))
        az = np.linspace(0.0, 2 * np.pi, n_az, endpoint=False)
        el_g, az_g = np.meshgrid(el, az, indexing="ij")
        d = np.stack([np.cos(el_g) * np.cos(az_g), np.cos(el_g) * np.sin(az_g), np.sin(el_g)], -1)
        return d.reshape(-1, 3)


@dataclass
class LidarScan:
    vehicle: str
    snapshot: int
    stamp_ns: int
    points: np.ndarray  # float32 [N, 3], sensor frame (REP 103)
    ring: np.ndarray  # uint8 [N], laser channel 0 (lowest) .. channels-1
    pose: np.ndarray  # float64 [4]: sensor x, y, z, yaw in the world frame
    velocity: np.ndarray  # float64 [3], m/s, world frame
    hit_object: np.ndarray  # int32 [N], index into World.object_names (ground truth, not sent)


def yaw_rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def sensor_to_world(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Sensor-frame points (REP 103) to the world frame, given pose (x, y, z, yaw).

    Written out per coordinate, ((x r_i0 + y r_i1) + z r_i2) + t_i, rather than as a matmul: BLAS
    may fuse or reorder the products (its rounding differs between machines), and the scar node's
    compiled kernel (somv2v/scar/features_kernel.py) must reproduce these coordinates bit for bit."""
    r = yaw_rotation(float(pose[3]))
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(pose[:3], dtype=np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    out = np.empty_like(p)
    for i in range(3):
        out[:, i] = ((x * r[i, 0] + y * r[i, 1]) + z * r[i, 2]) + t[i]
    return out


class LidarSimulator:
    """Scans of a ``World``; deterministic for a seed (noise depends on seed, vehicle, snapshot)."""

    def __init__(self, world: World, config: LidarConfig | None = None, seed: int = 0):
        self.world = world
        self.config = config or LidarConfig()
        self.seed = seed
        self._dirs = self.config.directions()
        self._ring = np.repeat(np.arange(self.config.channels, dtype=np.uint8),
                               self.config.points_per_sweep // self.config.channels)
        self._snapshot = None
        self._intersector = None
        self._owner = None

    def _prepare(self, snapshot: int):
        if self._snapshot != snapshot:
            verts, faces, owner = self.world.arrays_at(snapshot)
            self._intersector = EmbreeCaster(verts, faces)
            self._owner = owner
            self._snapshot = snapshot

    def _rng(self, vehicle: str, snapshot: int) -> np.random.Generator:
        vid = self.world.object_index[vehicle]
        return np.random.default_rng([self.seed, vid, snapshot])

    def scan(self, vehicle: str, snapshot: int) -> LidarScan:
        sc = self.world.scenario
        sc.check_snapshot(snapshot)
        v = self.world.vehicles[vehicle]
        self._prepare(snapshot)
        origin = v.mount_world(snapshot)
        rot = yaw_rotation(v.yaw)
        dirs_w = self._dirs @ rot.T
        origins = np.broadcast_to(origin, dirs_w.shape)
        tri, dist = self._intersector.cast(origins, dirs_w)
        hit = np.flatnonzero(tri >= 0)  # ray indices: already ring by ring, azimuth by azimuth
        owner = self._owner[tri[hit]]
        cfg = self.config
        noise = self._rng(vehicle, snapshot).normal(0.0, cfg.range_noise_std_m, size=len(self._dirs))
        rng_noisy = dist[hit] + noise[hit]
        keep = (owner != self.world.object_index[vehicle]) & (rng_noisy >= cfg.min_range_m) & \
            (rng_noisy <= cfg.max_range_m)
        ray = hit[keep]
        pts = self._dirs[ray] * rng_noisy[keep][:, None]
        return LidarScan(
            vehicle=vehicle, snapshot=snapshot, stamp_ns=sc.stamp_ns(snapshot),
            points=pts.astype(np.float32), ring=self._ring[ray],
            pose=np.array([origin[0], origin[1], origin[2], v.yaw]),
            velocity=v.velocity_mps(snapshot, sc.rate_hz), hit_object=owner[keep])
