"""Frame conventions at the edge: everything inside somv2v is REP 103 (x forward, y left, z up; world ENU).

AirSim (and so SynthSoM) logs a NED world (x north, y east, z down) and FRD sensors
(x forward, y right, z down). Both are right-handed, so one proper rotation each turns
them into ENU / FLU:
    world  ENU = W @ NED,   W = [[0,1,0],[1,0,0],[0,0,-1]]   (east, north, up)
    sensor FLU = S @ FRD,   S = diag(1, -1, -1)
and a pose R_ned (sensor FRD -> world NED) becomes R_enu = W R_ned S^T.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


def pose_matrix(t, quat_xyzw=None, rpy=None) -> np.ndarray:
    """4x4 from a translation and a quaternion (x, y, z, w) or roll, pitch, yaw (rad, extrinsic xyz = ROS RPY)."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(t, float)
    if quat_xyzw is not None:
        q = np.asarray(quat_xyzw, float)
        if not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
            raise ValueError(f"quaternion {q.tolist()} is not a rotation")
        T[:3, :3] = Rotation.from_quat(q).as_matrix()
    elif rpy is not None:
        T[:3, :3] = Rotation.from_euler("xyz", np.asarray(rpy, float)).as_matrix()
    return T


def yaw_pose(x, y, z, yaw) -> np.ndarray:
    return pose_matrix((x, y, z), rpy=(0.0, 0.0, yaw))


def ned_pose_to_enu(T_ned: np.ndarray) -> np.ndarray:
    """A sensor pose (FRD sensor in a NED world) as a FLU sensor in an ENU world."""
    T = np.eye(4)
    T[:3, :3] = NED_TO_ENU @ T_ned[:3, :3] @ FRD_TO_FLU.T
    T[:3, 3] = NED_TO_ENU @ T_ned[:3, 3]
    return T


def frd_points_to_flu(points: np.ndarray) -> np.ndarray:
    return (np.asarray(points, np.float32) * np.array([1.0, -1.0, -1.0], np.float32)).astype(np.float32)


def ned_vector_to_enu(v) -> np.ndarray:
    return NED_TO_ENU @ np.asarray(v, float)


def level(points: np.ndarray, T: np.ndarray):
    """(points', pose4) with points' in a level sensor frame and pose4 = (x, y, z, yaw).

    somv2v's LidarScan carries only the yaw of the sensor; a tilted sensor's points are rotated
    by the roll and pitch here so that sensor_to_world(points', pose4) == T applied to points."""
    R = T[:3, :3]
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    tilt = Rz.T @ R
    pts = np.asarray(points, np.float32)
    if not np.allclose(tilt, np.eye(3), atol=1e-12):
        pts = (pts.astype(np.float64) @ tilt.T).astype(np.float32)
    return pts, np.array([T[0, 3], T[1, 3], T[2, 3], yaw])
