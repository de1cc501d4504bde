"""ScaR preprocessing and features (paper Sec. III-A) — the one implementation used by the
dataset builder and by the live ``scar`` node.

Steps, on the Tx and Rx clouds already in the world frame:
1. concatenate them;
2. ground removal: drop z < H_g;
3. height filter: drop z > H_h (upper building floors: scatterers near ground vehicles are
   not up there, paper Sec. III-A);
4. visibility region (VR): keep points inside the ellipsoid with Tx and Rx as foci.
   The paper sizes the major axis 2a from the RT scatterers, which do not exist at
   inference. The paper also says the minor axis 2b and the focal length 2c both equal
   D_tcv; with a^2 = b^2 + c^2 that fixes 2a = sqrt(2) * D_tcv — a rule that needs no RT.
   For short links it would shrink the VR to the two cars, so 2a is at least
   D_tcv + 2 * ``vr_min_margin_m``.
5. bounding box of the valid points, divided into g x g = 80 x 80 cells:
   density (points / cell area), maximum height (0 where empty), and position encoding
   (mean of the horizontal distances from the cell centre to Tx and Rx; empty cells get the
   maximum over occupied cells, as the paper says).
The label: scatterers inside the VR and the box, counted on the s x s = 10 x 10 grid of the
same box, divided by the label-cell area (density xi).

Array layout: ``maps[c, ix, iy]`` with ix along x (east) from xmin and iy along y (north)
from ymin; ``label[ix, iy]`` likewise. One label cell covers exactly (g/s) x (g/s) = 8 x 8
feature cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from somv2v.errors import SomError


@dataclass(frozen=True)
class FeatureConfig:
    h_ground_m: float = 0.2  # H_g
    h_max_m: float = 8.0  # H_h
    vr_min_margin_m: float = 10.0
    grid: int = 80  # g_x = g_y
    label_grid: int = 10  # s_x = s_y
    min_box_m: float = 2.0  # a box side never shrinks below this (degenerate clouds)

    def __post_init__(self):
        if self.grid % self.label_grid:
            raise SomError(f"feature grid {self.grid} must be a multiple of the label grid {self.label_grid}")


@dataclass
class LinkFeatures:
    maps: np.ndarray  # float32 [3, g, g]: density, max height, position encoding
    box: np.ndarray  # float64 [4]: xmin, ymin, xmax, ymax
    valid_points: np.ndarray  # float32 [M, 3], world frame
    n_valid: int

    @property
    def cell_area(self) -> float:
        g = self.maps.shape[-1]
        return float((self.box[2] - self.box[0]) * (self.box[3] - self.box[1]) / g**2)


def vr_major_axis(distance: float, config: FeatureConfig) -> float:
    """2a of the VR ellipsoid for a link of length ``distance`` (see the module docstring)."""
    return max(np.sqrt(2.0) * distance, distance + 2.0 * config.vr_min_margin_m)


def in_vr(points: np.ndarray, tx: np.ndarray, rx: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """Mask of points inside the VR ellipsoid (sum of focal distances <= 2a)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tx, rx = np.asarray(tx, float), np.asarray(rx, float)
    d = float(np.linalg.norm(rx - tx))
    # Per-coordinate arithmetic: ~3x faster than norm(axis=1) on [N, 3] (the live node's hot path).
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    st = np.sqrt((x - tx[0]) ** 2 + (y - tx[1]) ** 2 + (z - tx[2]) ** 2)
    sr = np.sqrt((x - rx[0]) ** 2 + (y - rx[1]) ** 2 + (z - rx[2]) ** 2)
    return st + sr <= vr_major_axis(d, config)


def height_filter(points: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """Steps 2-3: drop ground points (z < H_g) and tall points (z > H_h)."""
    z = points[:, 2]
    return points[(z >= config.h_ground_m) & (z <= config.h_max_m)]


def valid_points(tx_points_world, rx_points_world, tx_pos, rx_pos, config: FeatureConfig) -> np.ndarray:
    """Steps 1-4: merged, ground- and height-filtered, VR-filtered points (world frame)."""
    pts = np.concatenate([np.asarray(tx_points_world, np.float64).reshape(-1, 3),
                          np.asarray(rx_points_world, np.float64).reshape(-1, 3)])
    pts = height_filter(pts, config)
    return pts[in_vr(pts, np.asarray(tx_pos, float), np.asarray(rx_pos, float), config)]


def bounding_box(points: np.ndarray, tx_pos, rx_pos, config: FeatureConfig) -> np.ndarray:
    """Box of the valid points; with too few points, the box of Tx and Rx (both padded)."""
    if len(points) >= 2:
        x, y = points[:, 0], points[:, 1]
        lo, hi = np.array([x.min(), y.min()]), np.array([x.max(), y.max()])
    else:
        ends = np.stack([np.asarray(tx_pos, float)[:2], np.asarray(rx_pos, float)[:2]])
        lo, hi = ends.min(0), ends.max(0)
    mid, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, config.min_box_m / 2)
    return np.array([mid[0] - half[0], mid[1] - half[1], mid[0] + half[0], mid[1] + half[1]])


def cell_index(xy: np.ndarray, box: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell (ix, iy) of each point on an n x n grid of ``box``, and the mask of points inside.

    Cells are half-open [lo, hi) as in the paper's eq. (4); the box's upper edges belong to
    the last cell so that the extreme points that define the box are counted.
    """
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    ux = (xy[:, 0] - box[0]) * (n / (box[2] - box[0]))
    uy = (xy[:, 1] - box[1]) * (n / (box[3] - box[1]))
    inside = (ux >= 0) & (ux <= n) & (uy >= 0) & (uy <= n)
    ix = np.clip(ux.astype(np.int64), 0, n - 1)  # truncation == floor for the inside points
    iy = np.clip(uy.astype(np.int64), 0, n - 1)
    return ix, iy, inside


def extract_features(tx_points_world, rx_points_world, tx_pos, rx_pos,
                     config: FeatureConfig | None = None) -> LinkFeatures:
    """The 3 x g x g ScaR input of one link (paper Sec. III-A)."""
    cfg = config or FeatureConfig()
    tx_pos, rx_pos = np.asarray(tx_pos, float), np.asarray(rx_pos, float)
    pts = valid_points(tx_points_world, rx_points_world, tx_pos, rx_pos, cfg)
    box = bounding_box(pts, tx_pos, rx_pos, cfg)
    g = cfg.grid
    cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
    ix, iy, _ = cell_index(pts[:, :2], box, g)
    flat = ix * g + iy
    counts = np.bincount(flat, minlength=g * g).reshape(g, g)
    height = np.zeros(g * g)
    if len(pts):
        np.maximum.at(height, flat, pts[:, 2])
    height = height.reshape(g, g)
    cx = box[0] + (np.arange(g) + 0.5) * cw
    cy = box[1] + (np.arange(g) + 0.5) * ch
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    dist = 0.5 * (np.hypot(gx - tx_pos[0], gy - tx_pos[1]) + np.hypot(gx - rx_pos[0], gy - rx_pos[1]))
    occupied = counts > 0
    fill = dist[occupied].max() if occupied.any() else dist.max()
    pos_enc = np.where(occupied, dist, fill)
    maps = np.stack([counts / (cw * ch), height, pos_enc]).astype(np.float32)
    return LinkFeatures(maps=maps, box=box, valid_points=pts.astype(np.float32), n_valid=len(pts))


def scatterer_label(scatterers_world, box, tx_pos, rx_pos, config: FeatureConfig | None = None):
    """The s x s scatterer-density label: scatterers inside the VR and the box, per m^2.

    Returns (label float32 [s, s], mask of the scatterers that were counted).
    """
    cfg = config or FeatureConfig()
    s = cfg.label_grid
    sc = np.asarray(scatterers_world, np.float64).reshape(-1, 3)
    keep = in_vr(sc, np.asarray(tx_pos, float), np.asarray(rx_pos, float), cfg)
    ix, iy, inside = cell_index(sc[:, :2], np.asarray(box, float), s)
    keep &= inside
    counts = np.bincount(ix[keep] * s + iy[keep], minlength=s * s).reshape(s, s)
    area = (box[2] - box[0]) * (box[3] - box[1]) / s**2
    return (counts / area).astype(np.float32), keep


def label_cell_area(box, label_grid: int = 10) -> np.ndarray:
    """Area (m^2) of one label cell for each box in ``box`` [..., 4]."""
    box = np.asarray(box, np.float64)
    return (box[..., 2] - box[..., 0]) * (box[..., 3] - box[..., 1]) / label_grid**2
