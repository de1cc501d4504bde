"""A screenshot-style picture of the Foxglove view, drawn with matplotlib from an exported MCAP only
(`somv2v bag export --foxglove`): what a Foxglove 3D panel (top-down) and Plot panels would show.

    python -m somv2v.view.figure VIEW.mcap OUT.png [--link Car1-Car3] [--frame -1]
"""
from __future__ import annotations

import argparse

import numpy as np

from .decode import read_mcap


def _quat_yaw(q):
    return 2 * np.arctan2(q.z, q.w)


def load(path):
    by_topic = {}
    for topic, name, t, m in read_mcap(path):
        by_topic.setdefault(topic, []).append((t, m))
    return by_topic


def frame_to_world(tf: dict, frame_id: str):
    """xy [N, 2] in ``frame_id`` -> world, by the transforms ``tf`` (child -> (x, y, z, yaw) of world -> child);
    the world frame, and a frame without a transform, as they are."""
    fx, fy, _, fyaw = (0, 0, 0, 0) if frame_id == "world" else tf.get(frame_id, (0, 0, 0, 0))
    fc, fs = np.cos(fyaw), np.sin(fyaw)

    def world(q):
        q = np.asarray(q, float).reshape(-1, 2)
        return np.c_[fc * q[:, 0] - fs * q[:, 1] + fx, fs * q[:, 0] + fc * q[:, 1] + fy]
    return world


def render(path, out, link=None, frame=-1):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon
    d = load(path)
    links = sorted(t.split("/")[2] for t in d if t.endswith("/scene") and t.startswith("/links/"))
    if not links:
        raise SystemExit(f"{path}: no /links/<link>/scene topics (export a bag with the channel results)")
    link = link or links[0]
    scenes = d[f"/links/{link}/scene"]
    t_sel, su = scenes[frame]
    # the frame's transforms and clouds (world <- vehicle)
    tf = {}
    for t, m in d.get("/tf", []):
        if t <= t_sel:
            for tr in m.transforms:
                tf[tr.child_frame_id] = (tr.translation.x, tr.translation.y, tr.translation.z, _quat_yaw(tr.rotation))
    fig = plt.figure(figsize=(15, 8.2), facecolor="#1e1e24")
    ax = fig.add_axes([0.04, 0.04, 0.58, 0.92], facecolor="#15151a")
    for topic, rows in d.items():
        if not topic.endswith("/points"):
            continue
        rows = [r for r in rows if r[0] <= t_sel]
        if not rows:
            continue
        pc = rows[-1][1]
        x, y, z, yaw = tf.get(pc.frame_id, (0, 0, 0, 0))
        p = np.frombuffer(pc.data, np.float32).reshape(-1, pc.point_stride // 4)[:, :3].astype(float)
        c, s = np.cos(yaw), np.sin(yaw)
        w = np.c_[c * p[:, 0] - s * p[:, 1] + x, s * p[:, 0] + c * p[:, 1] + y, p[:, 2] + z]
        ax.scatter(w[:, 0], w[:, 1], c=np.clip(w[:, 2], 0, 8), cmap="turbo", s=1.2, lw=0, alpha=0.9, vmin=0, vmax=8)
    ents = {e.id.split("/")[-1]: e for e in su.entities}
    # the link's entities are in the map's frame: the world, or the street-aligned one scar chose (a transform
    # world -> frame on /tf, msgs/frames.py)
    world = frame_to_world(tf, ents["density"].frame_id)

    def cell(cube):   # the cube's footprint (axis-aligned in its frame) as world corners
        x, y, hx, hy = cube.pose.position.x, cube.pose.position.y, cube.size.x / 2, cube.size.y / 2
        return world([[x - hx, y - hy], [x + hx, y - hy], [x + hx, y + hy], [x - hx, y + hy]])
    for cube in ents["density"].cubes:
        ax.add_patch(Polygon(cell(cube), closed=True, color=(cube.color.r, cube.color.g, cube.color.b),
                             alpha=min(1.0, cube.color.a * 1.2), lw=0, zorder=3))
    for ln in ents["density"].lines:
        q = world([[p.x, p.y] for p in ln.points])
        ax.add_patch(Polygon(q, closed=True, fill=False, ec="#ffd900", lw=0.8, ls="--", zorder=3))
    for ln in ents["vr"].lines:
        q = world([[p.x, p.y] for p in ln.points])
        if len(q) > 2:
            ax.add_patch(Polygon(q, closed=True, fill=False, ec="#33e066", lw=1.5, zorder=4))
        else:
            ax.plot(q[:, 0], q[:, 1], color="white", lw=1.5, zorder=5)
    for cube in ents["clusters"].cubes:
        ax.add_patch(Polygon(cell(cube), closed=True, fc=(0.6, 0.2, 1.0, 0.25), ec=(0.6, 0.2, 1.0, 1), lw=1,
                             zorder=5))
    from .scene import CLASS_COLORS, CLASS_NAMES
    sp = ents["scatterers"].spheres
    if sp:
        xy = world([[s.pose.position.x, s.pose.position.y] for s in sp])
        col = np.array([[s.color.r, s.color.g, s.color.b] for s in sp])
        ax.scatter(xy[:, 0], xy[:, 1], c=col, s=36, edgecolors="black", lw=0.5, zorder=6)
    for k, rgba in CLASS_COLORS.items():
        ax.scatter([], [], color=rgba[:3], s=36, label=f"{CLASS_NAMES[k]} scatterer")
    # vehicles and link lines
    veh = [r for r in d.get("/scene/vehicles", []) if r[0] <= t_sel]
    if veh:
        for e in veh[-1][1].entities:
            if e.id.startswith("vehicle/") and e.frame_id in tf:
                x, y, _, yaw = tf[e.frame_id]
                L, W = e.cubes[0].size.x, e.cubes[0].size.y
                c, s = np.cos(yaw), np.sin(yaw)
                corners = np.array([[-L / 2, -W / 2], [L / 2, -W / 2], [L / 2, W / 2], [-L / 2, W / 2]])
                q = corners @ np.array([[c, s], [-s, c]]) + [x, y]
                ax.add_patch(Polygon(q, closed=True, fc="#e6e6f2", ec="black", lw=0.5, zorder=7))
                ax.text(x, y + 3, e.frame_id, color="white", fontsize=9, ha="center", zorder=8)
            for ln in e.lines:
                q = np.array([[p.x, p.y] for p in ln.points])
                ax.plot(q[:, 0], q[:, 1], color="#4dccff", lw=0.6, alpha=0.5, zorder=2)
    p0 = next(iter(ents["vr"].lines[-1].points))
    tx = world([[p0.x, p0.y]])[0]
    ax.set_xlim(tx[0] - 75, tx[0] + 75)
    ax.set_ylim(tx[1] - 50, tx[1] + 50)
    ax.set_aspect("equal")
    ax.tick_params(colors="#aaaaaa", labelsize=8)
    for s in ax.spines.values():
        s.set_color("#444444")
    ax.set_title(f"3D panel, top-down: {link} at t = {(t_sel - scenes[0][0]) / 1e9:.1f} s  "
                 "(LiDAR by height, ScaR density, sampled scatterers, clusters, VR ellipse)",
                 color="white", fontsize=10)
    ax.legend(loc="lower left", fontsize=8, facecolor="#222228", labelcolor="white", framealpha=0.8)
    # Plot panels from the JSON summaries
    keys = [("k_factor_db", "K-factor (dB)"), ("rms_delay_spread_ns", "RMS delay spread (ns)"),
            ("doppler_spread_hz", "Doppler spread (Hz)"), ("path_gain_db", "path gain (dB)")]
    shown = [link] + [l for l in links if l != link][:2]
    for i, (key, title) in enumerate(keys):
        pa = fig.add_axes([0.67, 0.76 - i * 0.235, 0.31, 0.19], facecolor="#15151a")
        for l in shown:
            rows = d.get(f"/links/{l}/summary", [])
            t0 = rows[0][0] if rows else 0
            ts = np.array([(t - t0) / 1e9 for t, _ in rows])
            v = np.array([np.nan if m[key] is None else m[key] for _, m in rows], float)
            pa.plot(ts, v, lw=1.2, label=l)
        pa.axvline((t_sel - scenes[0][0]) / 1e9, color="#888888", lw=0.8, ls=":")
        pa.set_title(title, color="white", fontsize=9, loc="left")
        pa.tick_params(colors="#aaaaaa", labelsize=7)
        for s in pa.spines.values():
            s.set_color("#444444")
        if i == 0:
            pa.legend(fontsize=7, facecolor="#222228", labelcolor="white", loc="best")
    fig.text(0.67, 0.01, "Plot panels: /links/<link>/summary (JSON); x: seconds", color="#aaaaaa", fontsize=8)
    fig.savefig(out, dpi=110, facecolor=fig.get_facecolor())
    plt.close(fig)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mcap")
    ap.add_argument("out")
    ap.add_argument("--link", default=None)
    ap.add_argument("--frame", type=int, default=-1)
    a = ap.parse_args(argv)
    print(render(a.mcap, a.out, a.link, a.frame))


if __name__ == "__main__":
    main()
