"""Figures of a ScaR evaluation: the paper's Fig. 10 breakdown and a predicted-vs-label map.

Written by ``somv2v evaluate --figures DIR`` from the same numbers as its table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PAPER_P_REG = {"high": 0.85, "medium": 0.88, "low": 0.89}
CATS = (("0_0", "0_0"), ("nz_nz", "Non-0_Non-0"), ("nz_0", "Non-0_0"), ("0_nz", "0_Non-0"))


def breakdown_figure(res: dict, path: Path) -> Path:
    """Fig. 10 (classification breakdown per VTD) beside P_reg per VTD with the paper's values."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vtds = list(res["vtd"])
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    w = 0.2
    x = np.arange(len(vtds))
    for k, (key, name) in enumerate(CATS):
        v = [100 * res["vtd"][t]["model"]["breakdown"][key] for t in vtds]
        bars = a.bar(x + (k - 1.5) * w, v, w, label=name)
        a.bar_label(bars, fmt="%.1f", fontsize=7)
    a.set_yscale("log")
    a.set_ylim(0.1, 200)
    a.set_xticks(x, [f"{t} VTD\nP_cla {100 * res['vtd'][t]['model']['p_cla']:.1f} %" for t in vtds])
    a.set_ylabel("share of cells (%)")
    a.set_title(f"ScaR classification breakdown ({res['split']} split)")
    a.legend(fontsize=8, ncol=4, loc="upper right")
    preds = (("model", "ScaR"), ("lidar-occupancy", "LiDAR occupancy"))
    for k, (key, name) in enumerate(preds):
        if any(res["vtd"][t].get(key) is None for t in vtds):
            continue  # no occupancy baseline (no density to give it)
        bars = b.bar(x + (k - 0.5) * 0.35, [100 * res["vtd"][t][key]["p_reg"] for t in vtds], 0.35, label=name)
        b.bar_label(bars, fmt="%.0f", fontsize=7)
    b.scatter(x, [100 * PAPER_P_REG.get(t, np.nan) for t in vtds], marker="_", s=400, c="k", label="paper")
    b.set_xticks(x, vtds)
    b.set_ylim(0, 100)
    b.set_ylabel("P_reg (%)")
    b.set_title("density accuracy")
    b.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def example_figure(ex: dict, path: Path, title: str) -> Path:
    """One link: LiDAR density map, label and prediction (scatterers per cell) on the same box."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    box = ex["box"]
    ext = [box[0], box[2], box[1], box[3]]
    area = (box[2] - box[0]) * (box[3] - box[1]) / ex["label"].size
    fig, ax = plt.subplots(1, 3, figsize=(12, 4))
    ax[0].imshow(np.log1p(ex["features"][0].T), origin="lower", extent=ext, cmap="Greys")
    ax[0].set_title("LiDAR point density (log)")
    vmax = max(1.0, float(ex["label"].max() * area), float(ex["pred"].max() * area))
    for a, key, name in ((ax[1], "label", "ray-traced label"), (ax[2], "pred", "ScaR prediction")):
        im = a.imshow((ex[key] * area).T, origin="lower", extent=ext, cmap="magma", vmin=0, vmax=vmax)
        a.set_title(f"{name} (scatterers per cell)")
        fig.colorbar(im, ax=a, fraction=0.046)
    for a in ax:
        a.plot(*ex["tx"][:2], "c^", ms=8)
        a.plot(*ex["rx"][:2], "gv", ms=8)
        a.set_xlabel("x (m)")
    ax[0].set_ylabel("y (m)")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
