"""somv2v messages -> foxglove.PointCloud, SceneUpdate, FrameTransforms and the JSON link summary.

Frames: "world" (somv2v's REP 103 world), one frame per vehicle (its LiDAR, yaw-only), and a link map's
street-aligned frame where scar turned its grid (msgs/frames.py), published as FrameTransforms world -> frame,
so the clouds stay in the sensor frame and the maps in theirs.
"""
from __future__ import annotations

import json

import numpy as np

from msgs.types import SCAT_DYNAMIC, SCAT_STATIC, SCAT_UNKNOWN

CLASS_COLORS = {SCAT_STATIC: (0.15, 0.45, 1.0, 1.0), SCAT_DYNAMIC: (1.0, 0.35, 0.1, 1.0),
                SCAT_UNKNOWN: (0.7, 0.7, 0.7, 1.0)}
CLASS_NAMES = {SCAT_STATIC: "static", SCAT_DYNAMIC: "dynamic", SCAT_UNKNOWN: "unknown"}
CAR_SIZE = (4.5, 1.8, 1.45)       # the crossroad scenario's car (length, width, height)
VR_MARGIN_M = 10.0                # FeatureConfig.vr_min_margin_m

SUMMARY_SCHEMA = {
    "title": "somv2v.LinkSummary",
    "description": "One link's channel at one frame (somv2v ChannelState.summary plus latency)",
    "type": "object",
    "properties": {
        "link": {"type": "string"}, "tx": {"type": "string"}, "rx": {"type": "string"},
        "stamp_ns": {"type": "integer"},
        "distance_m": {"type": ["number", "null"]},
        "k_factor_db": {"type": ["number", "null"],
                        "description": "Ricean K; null when not finite (k_factor_inf says which infinity)"},
        "k_factor_inf": {"type": ["string", "null"], "enum": ["-inf", "+inf", None],
                         "description": "-inf: the LoS is blocked; +inf: LoS only (no scattered power); "
                                        "null: k_factor_db is finite (or unknown)"},
        "rms_delay_spread_ns": {"type": ["number", "null"]},
        "doppler_spread_hz": {"type": ["number", "null"]},
        "path_gain_db": {"type": ["number", "null"]},
        "n_paths": {"type": "integer"},
        "latency_ms": {"type": ["number", "null"], "description": "end-to-end: from the earliest source scan's publication"},
    },
    "required": ["link", "stamp_ns", "n_paths"],
}


def _fx():
    import foxglove.messages as m
    return m


MAX_STAMP_NS = (2**32 - 1) * 1_000_000_000 + 999_999_999   # Foxglove's Timestamp: uint32 seconds


def timestamp(ns: int):
    return _fx().Timestamp(sec=int(ns // 1_000_000_000), nsec=int(ns % 1_000_000_000))


def _quat_yaw(yaw: float):
    return _fx().Quaternion(x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))


def _pose(x=0.0, y=0.0, z=0.0, yaw=0.0):
    m = _fx()
    return m.Pose(position=m.Vector3(x=float(x), y=float(y), z=float(z)), orientation=_quat_yaw(yaw))


def _color(rgba):
    return _fx().Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def frame_transforms(scans) -> object:
    """world -> <vehicle> for every scan (LidarScan pose: x, y, z, yaw)."""
    m = _fx()
    out = []
    for s in scans:
        x, y, z, yaw = (float(v) for v in s.pose)
        out.append(m.FrameTransform(timestamp=timestamp(s.header.stamp_ns), parent_frame_id="world",
                                    child_frame_id=s.vehicle, translation=m.Vector3(x=x, y=y, z=z),
                                    rotation=_quat_yaw(yaw)))
    return m.FrameTransforms(transforms=out)


def map_frame(smap) -> tuple[str, float]:
    """(frame id, yaw in degrees against the world) of a ScattererMap's geometry: scar's street-aligned frame
    (msgs/frames.py) or the world; a frame id this view does not know is drawn in the world, as before."""
    from msgs.frames import WORLD, frame_yaw_deg
    yaw = frame_yaw_deg(smap.header.frame_id)
    return (WORLD, 0.0) if yaw is None or yaw == 0.0 else (smap.header.frame_id, yaw)


def map_frame_transform(smap):
    """world -> the map's street-aligned frame (a turn about z through the origin), or None for the world."""
    frame, yaw = map_frame(smap)
    if yaw == 0.0:
        return None
    m = _fx()
    return m.FrameTransforms(transforms=[m.FrameTransform(
        timestamp=timestamp(smap.header.stamp_ns), parent_frame_id="world", child_frame_id=frame,
        translation=m.Vector3(x=0.0, y=0.0, z=0.0), rotation=_quat_yaw(np.radians(yaw)))])


def point_cloud(scan, max_points: int = 0):
    """The scan as a foxglove.PointCloud in its vehicle's frame (float32 x, y, z; every k-th point above max_points)."""
    m = _fx()
    pts = np.ascontiguousarray(scan.points, np.float32)
    if max_points and len(pts) > max_points:
        pts = pts[:: int(np.ceil(len(pts) / max_points))]
    F = m.PackedElementFieldNumericType.Float32
    fields = [m.PackedElementField(name=c, offset=4 * i, type=F) for i, c in enumerate("xyz")]
    return m.PointCloud(timestamp=timestamp(scan.header.stamp_ns), frame_id=scan.vehicle, pose=_pose(),
                        point_stride=12, fields=fields, data=pts.tobytes())


def vr_ellipse(tx, rx, n: int = 72, z: float = 0.05) -> np.ndarray:
    """The VR ellipse in the ground plane: foci Tx and Rx, 2a = max(sqrt(2) D, D + 2 margin)."""
    tx, rx = np.asarray(tx[:2], float), np.asarray(rx[:2], float)
    d = float(np.linalg.norm(rx - tx))
    a = max(np.sqrt(2.0) * d, d + 2 * VR_MARGIN_M) / 2
    b = np.sqrt(max(a * a - (d / 2) ** 2, 0.0))
    ang = np.arctan2(*(rx - tx)[::-1]) if d > 0 else 0.0
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(ang), np.sin(ang)
    e = np.c_[a * np.cos(t), b * np.sin(t)] @ np.array([[c, s], [-s, c]]) + (tx + rx) / 2
    return np.c_[e, np.full(n, z)]


def _points(xyz):
    m = _fx()
    return [m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in xyz]


def link_scene(smap) -> object:
    """One link: predicted density grid, sampled scatterers by class, clusters, VR ellipse, the link line."""
    m = _fx()
    ts = timestamp(smap.header.stamp_ns)
    # the map's geometry is in its own frame (the streets' grid, msgs/frames.py): Foxglove places it by the
    # transform ViewPublisher logs beside it
    frame = map_frame(smap)[0]
    lifetime = m.Duration(sec=0, nsec=500_000_000)   # gone if the link stops updating
    link = smap.link
    ents = []
    # density grid: one flat cube per non-empty cell, opacity by density
    d = np.asarray(smap.density, float)
    xmin, ymin, xmax, ymax = (float(v) for v in smap.box)
    n = d.shape[0]
    dx, dy = (xmax - xmin) / n, (ymax - ymin) / n
    top = float(d.max()) if d.size and d.max() > 0 else 1.0
    cubes = []
    for ix, iy in zip(*np.nonzero(d > 0)):
        a = 0.15 + 0.7 * float(d[ix, iy]) / top
        cubes.append(m.CubePrimitive(pose=_pose(xmin + (ix + 0.5) * dx, ymin + (iy + 0.5) * dy, 0.02),
                                     size=m.Vector3(x=dx, y=dy, z=0.04), color=_color((1.0, 0.85, 0.0, a))))
    box = np.array([[xmin, ymin, 0.03], [xmax, ymin, 0.03], [xmax, ymax, 0.03], [xmin, ymax, 0.03]])
    ents.append(m.SceneEntity(timestamp=ts, frame_id=frame, id=f"{link}/density", lifetime=lifetime,
                              cubes=cubes, lines=[m.LinePrimitive(type=m.LinePrimitiveLineType.LineLoop, pose=_pose(),
                                                                  thickness=0.1, points=_points(box),
                                                                  color=_color((1.0, 0.85, 0.0, 0.8)))],
                              metadata=[m.KeyValuePair(key="max_density_per_m2", value=f"{top:.4g}")]))
    # sampled scatterers, coloured by class
    sc = np.asarray(smap.scatterers, float).reshape(-1, 3)
    cls = np.asarray(smap.scatterer_class)
    spheres = [m.SpherePrimitive(pose=_pose(*p), size=m.Vector3(x=0.6, y=0.6, z=0.6),
                                 color=_color(CLASS_COLORS.get(int(c), CLASS_COLORS[SCAT_UNKNOWN])))
               for p, c in zip(sc, cls)]
    ents.append(m.SceneEntity(timestamp=ts, frame_id=frame, id=f"{link}/scatterers", lifetime=lifetime,
                              spheres=spheres))
    # clusters: a translucent box around each cluster's members and its label
    cl = np.asarray(smap.scatterer_cluster)
    cubes, texts = [], []
    for k in sorted(set(cl.tolist()) - {-1}):
        p = sc[cl == k]
        lo, hi = p.min(0) - 0.5, p.max(0) + 0.5
        c = (lo + hi) / 2
        cubes.append(m.CubePrimitive(pose=_pose(*c), size=m.Vector3(x=hi[0] - lo[0], y=hi[1] - lo[1], z=hi[2] - lo[2]),
                                     color=_color((0.6, 0.2, 1.0, 0.25))))
        texts.append(m.TextPrimitive(pose=_pose(c[0], c[1], hi[2] + 0.5), billboard=True, font_size=14.0,
                                     scale_invariant=True, color=_color((0.6, 0.2, 1.0, 1.0)), text=f"cluster {k}"))
    ents.append(m.SceneEntity(timestamp=ts, frame_id=frame, id=f"{link}/clusters", lifetime=lifetime,
                              cubes=cubes, texts=texts))
    # the VR ellipse and the link line
    tx, rx = np.asarray(smap.tx_pose[:3], float), np.asarray(smap.rx_pose[:3], float)
    lines = [m.LinePrimitive(type=m.LinePrimitiveLineType.LineLoop, pose=_pose(), thickness=0.15,
                             points=_points(vr_ellipse(tx, rx)), color=_color((0.2, 0.9, 0.4, 0.9))),
             m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, pose=_pose(), thickness=0.1,
                             points=_points([tx, rx]), color=_color((1.0, 1.0, 1.0, 0.9)))]
    ents.append(m.SceneEntity(timestamp=ts, frame_id=frame, id=f"{link}/vr", lifetime=lifetime, lines=lines))
    return m.SceneUpdate(entities=ents)


def vehicles_scene(scans, links=(), positions=None) -> object:
    """The vehicles (a car-sized box under each LiDAR, with its name) and the lines of the links between them.
    ``positions``: vehicle -> (x, y, z) for the lines, of every vehicle heard lately (default: the scans'), so
    that a frame a slower sensor has no sweep in keeps its links drawn; with no line to draw, no `links` entity is
    sent (an empty one replaced the lines: at 10 and 20 Hz the link blinked at 10 Hz, a review)."""
    m = _fx()
    ents = []
    pos = dict(positions or {})
    for s in scans:
        x, y, z, yaw = (float(v) for v in s.pose)
        pos[s.vehicle] = (x, y, z)
        L, W, H = CAR_SIZE
        ents.append(m.SceneEntity(
            timestamp=timestamp(s.header.stamp_ns), frame_id=s.vehicle, id=f"vehicle/{s.vehicle}",
            lifetime=m.Duration(sec=1, nsec=0),
            cubes=[m.CubePrimitive(pose=_pose(0.0, 0.0, H / 2 - z), size=m.Vector3(x=L, y=W, z=H),
                                   color=_color((0.9, 0.9, 0.95, 0.8)))],
            texts=[m.TextPrimitive(pose=_pose(0.0, 0.0, 1.0), billboard=True, font_size=16.0, scale_invariant=True,
                                   color=_color((1, 1, 1, 1)), text=s.vehicle)]))
    lines = []
    for link in links:
        tx, _, rx = link.partition("-")
        if tx in pos and rx in pos:
            lines.append(m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, pose=_pose(), thickness=0.05,
                                         points=_points([pos[tx], pos[rx]]), color=_color((0.3, 0.8, 1.0, 0.6))))
    if scans and lines:
        ents.append(m.SceneEntity(timestamp=timestamp(max(s.header.stamp_ns for s in scans)), frame_id="world",
                                  id="links", lifetime=m.Duration(sec=1, nsec=0), lines=lines))
    return m.SceneUpdate(entities=ents)


def _num(v):
    v = float(v)
    return v if np.isfinite(v) else None


def _inf(v):
    v = float(v)
    return None if not np.isinf(v) else "+inf" if v > 0 else "-inf"


def summary(state, latency_ms: float | None = None) -> dict:
    """The JSON link summary (SUMMARY_SCHEMA): numbers Plot panels can draw; -inf / NaN become null, and
    k_factor_inf tells a blocked LoS (-inf) from LoS only (+inf)."""
    s = state.summary
    rms = s.get("rms_delay_spread_s", np.nan)
    k = s.get("k_factor_db", np.nan)
    return {"link": state.link, "tx": state.tx, "rx": state.rx, "stamp_ns": int(state.header.stamp_ns),
            "distance_m": _num(s.get("distance_m", np.nan)), "k_factor_db": _num(k),
            # both infinities were null, a blocked LoS and LoS only alike (a client probe, 23rd session)
            "k_factor_inf": _inf(k),
            "rms_delay_spread_ns": _num(rms * 1e9) if rms is not None else None,
            "doppler_spread_hz": _num(s.get("doppler_spread_hz", np.nan)),
            "path_gain_db": _num(s.get("path_gain_db", np.nan)), "n_paths": int(len(state.delay_s)),
            "latency_ms": _num(latency_ms) if latency_ms is not None else None}


def summary_schema_bytes() -> bytes:
    return json.dumps(SUMMARY_SCHEMA).encode()
