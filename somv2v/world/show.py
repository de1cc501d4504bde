"""Top-down picture of one snapshot and link (like the paper's Fig. 3c).

Building footprints, the valid LiDAR points of the link (Tx + Rx clouds after the ground,
height and VR filters, recomputed by the deterministic LiDAR simulator), the ray-traced
scatterers stored in the dataset, the VR ellipse, and the 10 x 10 label grid on the box.
Right: the label (scatterer density) next to the LiDAR density map of the same box.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError, SomError


def _scenario_for(manifest: dict, scenario_path):
    from somv2v.world.scenario import DEFAULT_SCENARIO, load_scenario

    cands = [scenario_path] if scenario_path else [manifest["scenario"], DEFAULT_SCENARIO]
    for c in cands:
        if c and Path(c).is_file():
            if hashlib.sha256(Path(c).read_bytes()).hexdigest() != manifest["scenario_sha256"]:
                if scenario_path:
                    raise SomError(f"{c}: is not the scenario this dataset was built from (checksum differs)")
                continue
            return load_scenario(c)
    raise SomError(f"the scenario of this dataset ({manifest['scenario']}) is not here; pass --scenario FILE")


FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


def figure_path(out) -> Path:
    """The file a `show` command writes: a name without a suffix gets .png (and is printed with it); a directory or
    a suffix matplotlib cannot write stops the command in one line (a probe, twentieth session: `--out plot.txt`
    was a traceback, and `--out plot` printed a name that was not the file)."""
    out = Path(out)
    if out.is_dir():
        raise SomError(f"--out {out}: is a directory; give a file name, e.g. {out / 'figure.png'}")
    if not out.suffix:
        return out.with_suffix(".png")
    if out.suffix.lower() not in FIGURE_SUFFIXES:
        raise SomError(f"--out {out}: a figure is written as {', '.join(FIGURE_SUFFIXES)}")
    return out


def show_link(root: Path, vtd: str, snapshot: int, link: str, out: Path, scenario=None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Rectangle

    from somv2v.scar.features import FeatureConfig, vr_major_axis, extract_features
    from somv2v.world.dataset import load_shard, read_manifest, shard_name
    from somv2v.world.lidar import LidarConfig, LidarSimulator, sensor_to_world
    from somv2v.world.background_links import dataset_scenario
    from somv2v.world.scene import World

    from somv2v.world.dataset import refuse_multi_scene
    refuse_multi_scene(root, "dataset show")
    man = read_manifest(root, vtd)
    if link not in man["links"]:
        raise SomError(f"--link {link!r}: not a link of this dataset (have {', '.join(man['links'])})")
    shard = Path(root) / vtd / shard_name(snapshot)
    if not shard.exists():
        from somv2v.world.dataset import shard_paths
        have = [int(q.stem.split("_")[-1]) for q in shard_paths(root, vtd)]
        listed = ", ".join(map(str, have[:8])) + (f", ... ({len(have)} in all)" if len(have) > 8 else "")
        raise DatasetError(f"{shard}: snapshot {snapshot} is not in the dataset (it has {listed or 'none'}); "
                           f"pass --snapshot N")
    z = load_shard(shard)
    li = man["links"].index(link)
    cfg = man["config"]
    # the links the shard holds: a training scene's may include background ones (world.background_links)
    sc = dataset_scenario(_scenario_for(man, scenario), vtd, int(cfg.get("background_ends", 0)),
                          man.get("role", "train"))
    lcfg, fcfg = LidarConfig(**cfg["lidar"]), FeatureConfig(**cfg["features"])
    world = World(sc, vtd)
    sim = LidarSimulator(world, lcfg, seed=cfg["lidar_seed"])
    ln = sc.links[li]
    clouds = {}
    for n in (ln.tx, ln.rx):
        s = sim.scan(n, snapshot)
        clouds[n] = sensor_to_world(s.points, s.pose)
    tx, rx = z["tx_pos"][li].astype(float), z["rx_pos"][li].astype(float)
    f = extract_features(clouds[ln.tx], clouds[ln.rx], tx, rx, fcfg)
    box = z["boxes"][li].astype(float)
    o0, o1 = z["scat_offsets"][li], z["scat_offsets"][li + 1]
    scat = z["scatterers"][o0:o1]

    fig, (ax, ax1, ax2) = plt.subplots(1, 3, figsize=(18, 6.4), gridspec_kw={"width_ratios": [1.6, 1, 1]})
    for b in sc.buildings:
        x0, y0, x1, y1 = b.footprint
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc="0.85", ec="0.5", lw=0.8, zorder=0))
    for vn, v in world.vehicles.items():
        c = v.centre(snapshot)
        L, W = v.size[0], v.size[1]
        horiz = abs(np.cos(v.yaw)) > 0.5
        w_, h_ = (L, W) if horiz else (W, L)
        ax.add_patch(Rectangle((c[0] - w_ / 2, c[1] - h_ / 2), w_, h_, fc="none", ec="tab:blue", lw=0.8, zorder=1))
    vp = f.valid_points
    ax.scatter(vp[:, 0], vp[:, 1], s=0.3, c=vp[:, 2], cmap="viridis", vmin=0, vmax=fcfg.h_max_m,
               label=f"valid LiDAR points ({len(vp)})", zorder=2, rasterized=True)
    ax.scatter(scat[:, 0], scat[:, 1], s=28, facecolors="none", edgecolors="red", lw=1.1,
               label=f"RT scatterers ({len(scat)})", zorder=4)
    d = np.linalg.norm(rx - tx)
    a2 = vr_major_axis(d, fcfg)
    b2 = np.sqrt(max(a2**2 - d**2, 0.0))
    ang = np.degrees(np.arctan2(rx[1] - tx[1], rx[0] - tx[0]))
    ax.add_patch(Ellipse(((tx[0] + rx[0]) / 2, (tx[1] + rx[1]) / 2), a2, b2, angle=ang, fc="none",
                         ec="tab:orange", lw=1.5, ls="--", label="VR ellipse", zorder=3))
    s_ = fcfg.label_grid
    for k in range(s_ + 1):
        x = box[0] + k * (box[2] - box[0]) / s_
        y = box[1] + k * (box[3] - box[1]) / s_
        ax.plot([x, x], [box[1], box[3]], c="k", lw=0.4, zorder=3)
        ax.plot([box[0], box[2]], [y, y], c="k", lw=0.4, zorder=3)
    ax.plot(*tx[:2], "^", c="magenta", ms=10, label=f"Tx {ln.tx}", zorder=5)
    ax.plot(*rx[:2], "s", c="cyan", mec="k", ms=9, label=f"Rx {ln.rx}", zorder=5)
    pad = 15
    ax.set_xlim(min(box[0], tx[0], rx[0]) - pad, max(box[2], tx[0], rx[0]) + pad)
    ax.set_ylim(min(box[1], tx[1], rx[1]) - pad, max(box[3], tx[1], rx[1]) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(f"{vtd} VTD, snapshot {snapshot}, link {link}")
    leg = ax.legend(loc="upper right", fontsize=8)
    leg.legend_handles[0].set_sizes([12])  # the point cloud's own marker is too small to see
    ext = [box[0], box[2], box[1], box[3]]
    im1 = ax1.imshow(np.log1p(z["features"][li, 0].astype(float)).T, origin="lower", extent=ext, cmap="magma")
    ax1.set_title("LiDAR density, log(1 + points/m$^2$)")
    fig.colorbar(im1, ax=ax1, fraction=0.046)
    im2 = ax2.imshow(z["labels"][li].T, origin="lower", extent=ext, cmap="Reds")
    ax2.set_title("label: scatterer density (1/m$^2$)")
    fig.colorbar(im2, ax=ax2, fraction=0.046)
    for a in (ax1, ax2):
        a.set_xlabel("x (m)")
        a.set_aspect("auto")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
