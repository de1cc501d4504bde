"""The LiDAR simulator: hits on mesh surfaces, the configured pattern, REP 103, determinism."""

import numpy as np
import pytest
import trimesh

from somv2v.world.lidar import LidarConfig, LidarSimulator, sensor_to_world


def test_hits_lie_on_mesh_surfaces(world_low):
    sim = LidarSimulator(world_low, LidarConfig(range_noise_std_m=0.0))
    scan = sim.scan("Car1", 50)
    pts = sensor_to_world(scan.points, scan.pose)
    mesh, _ = world_low.mesh_at(50)
    sub = pts[np.random.default_rng(0).choice(len(pts), 400, replace=False)]
    _, dist, _ = trimesh.proximity.closest_point(mesh, sub)
    assert dist.max() < 1e-3


def test_noise_moves_points_off_the_surface_by_about_sigma(world_low):
    sim = LidarSimulator(world_low, LidarConfig(range_noise_std_m=0.05))
    scan = sim.scan("Car2", 50)
    pts = sensor_to_world(scan.points, scan.pose)
    mesh, _ = world_low.mesh_at(50)
    _, dist, _ = trimesh.proximity.closest_point(mesh, pts[::60])
    assert 0.01 < np.median(dist) < 0.08


def test_pattern_range_and_sensor_frame(world_low):
    cfg = LidarConfig()
    sim = LidarSimulator(world_low, cfg)
    scan = sim.scan("Car4", 10)  # Car4 drives north: its sensor x axis is world +y
    assert scan.points.dtype == np.float32 and scan.points.shape[1] == 3
    assert 10_000 < len(scan.points) <= cfg.points_per_sweep
    assert set(np.unique(scan.ring)) <= set(range(cfg.channels))
    r = np.linalg.norm(scan.points, axis=1)
    assert r.max() <= cfg.max_range_m + 0.2 and r.min() >= cfg.min_range_m - 0.2
    el = np.degrees(np.arcsin(scan.points[:, 2] / r))
    assert el.min() > cfg.fov_down_deg - 1 and el.max() < cfg.fov_up_deg + 1
    assert scan.pose[3] == pytest.approx(np.pi / 2)
    assert np.allclose(scan.velocity, [0, 0.7, 0])
    # REP 103: a point straight ahead in the sensor frame is north of the car in the world.
    ahead = sensor_to_world(np.array([[5.0, 0, 0]]), scan.pose)[0]
    assert ahead[1] - scan.pose[1] == pytest.approx(5.0) and ahead[0] == pytest.approx(scan.pose[0])
    # No self-hits: the ego vehicle is filtered.
    assert world_low.object_index["Car4"] not in set(scan.hit_object)


def test_deterministic_for_a_seed(world_low):
    a = LidarSimulator(world_low, seed=3).scan("Car3", 7)
    b = LidarSimulator(world_low, seed=3).scan("Car3", 7)
    c = LidarSimulator(world_low, seed=4).scan("Car3", 7)
    assert np.array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)


def test_configurable_pattern(world_low):
    cfg = LidarConfig(channels=32, points_per_sweep=32 * 500, fov_up_deg=10, fov_down_deg=-30, max_range_m=40)
    scan = LidarSimulator(world_low, cfg).scan("Car1", 1)
    assert scan.ring.max() <= 31 and np.linalg.norm(scan.points, axis=1).max() <= 40.2
