"""Top-down PNG of a scenario: streets and lanes, buildings by material (height in m),
trees, parked and moving vehicles at one snapshot with their whole trajectories, and the
links of one traffic density."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from somv2v.world.scenario import Scenario

MATERIAL_COLOURS = {"concrete": "#9e9e9e", "brick": "#b5651d", "glass": "#7fb3d5", "metal": "#555555",
                    "wood": "#2e7d32"}


def show_scenario(sc: Scenario, out: Path, vtd: str = "high", snapshot: int = 1) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Patch, Rectangle

    from somv2v.world.validate import footprint_half

    sc.check_snapshot(snapshot)
    members = sc.vehicles_of(vtd)
    fig, ax = plt.subplots(figsize=(9, 9))
    gx, gy = sc.ground_size[0] / 2, sc.ground_size[1] / 2
    ox, oy = sc.ground_centre
    ax.add_patch(Rectangle((ox - gx, oy - gy), 2 * gx, 2 * gy, color="#f4f1e8", zorder=0))
    for st in sc.streets:
        h, r = st.corridor_half_width, st.road_half_width
        for half, col in ((h, "#dcdcdc"), (r, "#bdbdbd")):
            if st.axis == "x":
                ax.add_patch(Rectangle((st.start, st.centre - half), st.stop - st.start, 2 * half, color=col, zorder=1))
            else:
                ax.add_patch(Rectangle((st.centre - half, st.start), 2 * half, st.stop - st.start, color=col, zorder=1))
        for d in (1, -1):
            for off in st.lane_offsets(d):
                xs, ys = ([st.start, st.stop], [st.centre + off] * 2) if st.axis == "x" else (
                    [st.centre + off] * 2, [st.start, st.stop])
                ax.plot(xs, ys, color="white", lw=0.6, ls="--", zorder=2)
    for b in sc.buildings:
        x0, y0, x1, y1 = b.footprint
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=MATERIAL_COLOURS.get(b.material, "#cccccc"),
                               edgecolor="black", lw=0.5, zorder=3))
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, f"{b.height:.0f}", ha="center", va="center", fontsize=6, zorder=4)
    if sc.trees is not None:
        for x, y in sc.trees.positions():
            ax.add_patch(Circle((x, y), sc.trees.crown_radius, color=MATERIAL_COLOURS["wood"], alpha=0.6, zorder=3))
    link_names = set(sc.link_vehicles())
    for v in members:
        s = np.arange(1, sc.snapshots + 1, 10)
        k = v.travelled(s)
        tr = np.stack([v.start[0] + v.velocity[0] * k, v.start[1] + v.velocity[1] * k], 1)
        col = "#d62728" if v.name in link_names else "#1f4e79"
        if np.ptp(tr, axis=0).max() > 0:
            ax.plot(tr[:, 0], tr[:, 1], color=col, lw=0.8, alpha=0.5, zorder=5)
        c = v.centre(snapshot)
        hx, hy = footprint_half(v)
        ax.add_patch(Rectangle((c[0] - hx, c[1] - hy), 2 * hx, 2 * hy, color=col, zorder=6))
        if v.name in link_names:
            ax.text(c[0] + hx + 1, c[1] + hy + 1, v.name, fontsize=7, color=col, zorder=7)
    for ln in sc.links:
        a, b = sc.vehicles[ln.tx].centre(snapshot), sc.vehicles[ln.rx].centre(snapshot)
        ax.plot([a[0], b[0]], [a[1], b[1]], color="#d62728", lw=0.4, alpha=0.4, zorder=5)
    handles = [Patch(color=MATERIAL_COLOURS[m], label=m) for m in ("concrete", "brick", "glass")]
    handles += [Patch(color="#2e7d32", alpha=0.6, label="trees"), Patch(color="#d62728", label="link vehicles"),
                Patch(color="#1f4e79", label="other vehicles")]
    ax.legend(handles=handles, loc="upper right", fontsize=7)
    ax.set_xlim(ox - gx, ox + gx)
    ax.set_ylim(oy - gy, oy + gy)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_title(f"{sc.name} ({sc.kind}), {vtd} VTD: {len(members)} vehicles, snapshot {snapshot}; "
                 f"building heights in m", fontsize=9)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
