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
Optional extra layers (``FEATURE_LAYERS``, issue 10), appended after the paper's three in the
order given; the paper's three alone stay bit-identical to the builds without them. They are
computed by ``extra_layers`` from the box, Tx/Rx and the density map (and, for ``mirror``,
the valid points), in float32 geometry, so the live node (on fresh clouds) and training /
evaluation (on the stored shards, whose box and antennas are float32) get the same numbers:
- ``antennas``: Tx and Rx marks, a Gaussian bump (sigma 1.5 cells) at each; one layer for
  both, so A->B and B->A keep identical features (the label is reciprocal);
- ``excess``: excess path length d_T + d_R - D (m) of every cell centre, horizontal, with no
  fill (the paper's position encoding is flat where it is filled);
- ``occupancy``: 1 where the cell holds a valid point;
- ``cell_size``: two constant layers, cell width and height (m): the physical scale;
- ``mirror``: how far the cell's LiDAR surface is from being a mirror between Tx and Rx:
  |sin| of the angle between the local surface normal (principal axis of the cell's points
  in x-y) and the bisector of the directions to Tx and Rx; 1 where fewer than 3 points.
  Needs the points, so stored shards can only give it with regenerated clouds.
- ``specular`` / ``specular2``: the first- and second-order specular scores of the cell's LiDAR
  surface, 0 where it has none (``somv2v.scar.specular``); they need the points too.
- ``sbr``: the specular paths of depth <= 3 traced over the LiDAR surfaces by shooting and
  bouncing rays from Tx and Rx; per cell, how closely a traced path through it reaches the
  other antenna, summed over the depths (0 to 3; ``somv2v.scar.raylaunch``); needs the points.
- ``sbr_image``: the same launch's paths solved exactly by the image method on the cells' fitted
  surface lines; per cell, how many distinct traced cell sequences have a vertex there whose
  landing cell confirms it (a reflecting surface, turned as the line); needs the points.
- ``sbr_low``: as ``sbr_image``, from a second launch in which the cells lower than the antennas
  (car bodies, low walls: top >= ``raylaunch.LOW_TOP_M``) reflect too, keeping only the paths
  with a vertex on such a cell: the label's car-side bounces, which the first launch passes over.
- ``sbr_wide``: ``sbr_image`` from a launch over the link's two whole clouds (not only the VR's
  points) in the box grown by ``raylaunch.WIDE_MARGIN`` past each side, cropped to the box: the
  paths whose other vertices lie outside the VR (``raylaunch.sbr_wide_layer``); needs the clouds.
- ``sbr_wide_rays``: the same wide launch's ``sbr`` (how closely its rays reach the other antenna),
  cropped to the box; with ``sbr_wide`` it costs nothing more (one launch gives both).
- ``sbr_wide_fast``: ``sbr_wide`` from a launch of half the rays over a box grown by a quarter of
  its size past each side (not half): the cheaper wide layer (issue 13).
- ``sbr_wide_halfrays``: ``sbr_wide`` from a launch of half the rays over the same margin (half the
  box past each side): ``sbr_wide``'s reach at about ``sbr_wide_fast``'s launch cost.
- ``sbr_wide_coarse`` (``sbr_wide_coarse_fast``: half the rays): ``sbr_wide`` from a launch over the same
  margin on cells of 2 x 2 feature cells (a quarter as many cells, each crossed by a ray in half the
  steps), each launch cell's score repeated over its four feature cells.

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


# name -> number of channels it adds
FEATURE_LAYERS = {"antennas": 1, "excess": 1, "occupancy": 1, "cell_size": 2, "mirror": 1, "specular": 1,
                  "specular2": 1, "sbr": 1, "sbr_image": 1, "sbr_low": 1, "sbr_wide": 1,
                  "sbr_wide_rays": 1, "sbr_wide_fast": 1, "sbr_wide_halfrays": 1, "sbr_wide_coarse": 1,
                  "sbr_wide_coarse_fast": 1}
# need the valid points, not only the maps and the geometry (sbr_wide: the link's whole clouds, ``around``)
POINT_LAYERS = ("mirror", "specular", "specular2", "sbr", "sbr_image", "sbr_low", "sbr_wide", "sbr_wide_rays",
                "sbr_wide_fast", "sbr_wide_halfrays", "sbr_wide_coarse", "sbr_wide_coarse_fast")
AROUND_LAYERS = ("sbr_wide", "sbr_wide_rays", "sbr_wide_fast", "sbr_wide_halfrays", "sbr_wide_coarse",
                 "sbr_wide_coarse_fast")
# Why versions: a model is bound to the numbers its layers gave in training. Export writes each
# layer's version into the model's metadata and ScarModel.load refuses a model whose versions are
# not this code's, so a changed rule cannot silently feed an old model inputs it never saw. Bump a
# layer's version whenever its numbers change; a layer not listed, or a model without the metadata,
# is version 1.
LAYER_VERSIONS = {
    "sbr": 2,        # 2: the tree-crown rule (a cell is solid only if its points reach below the antennas' band top)
    "sbr_image": 2,  # 2: a path whose every vertex passes on its own cell counts 1 + IMAGE_OWN_CELL_BONUS
}


def layer_versions(layers) -> dict:
    """{layer: the version this code computes} for ``layers``."""
    return {x: LAYER_VERSIONS.get(x, 1) for x in check_layers(layers)}
ANTENNA_SIGMA_CELLS = 1.5


def check_layers(layers) -> tuple[str, ...]:
    """The layer names as a tuple, refusing unknown or repeated ones by name."""
    layers = tuple(layers or ())
    bad = [x for x in layers if x not in FEATURE_LAYERS]
    if bad:
        raise SomError(f"unknown feature layers {bad} (have {', '.join(FEATURE_LAYERS)})")
    if len(set(layers)) != len(layers):
        raise SomError(f"feature layers {list(layers)}: each at most once")
    return layers


def n_channels(layers=()) -> int:
    return 3 + sum(FEATURE_LAYERS[x] for x in check_layers(layers))


@dataclass
class LinkFeatures:
    maps: np.ndarray  # float32 [3 + extra, g, g]: density, max height, position encoding, then the extra layers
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


def height_limits_mask(z: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """Steps 2-3 on world heights z: True for the points kept (H_g <= z <= H_h)."""
    return (z >= config.h_ground_m) & (z <= config.h_max_m)


def height_filter(points: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """Steps 2-3: drop ground points (z < H_g) and tall points (z > H_h)."""
    return points[height_limits_mask(points[:, 2], config)]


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
        return box_of_extent(len(points), (x.min(), y.min()), (x.max(), y.max()), tx_pos, rx_pos, config)
    return box_of_extent(len(points), None, None, tx_pos, rx_pos, config)


def box_of_extent(n, lo, hi, tx_pos, rx_pos, config: FeatureConfig) -> np.ndarray:
    """``bounding_box`` from the extent (xmin, ymin), (xmax, ymax) of its ``n`` valid points."""
    if n >= 2:
        lo, hi = np.array(lo, np.float64), np.array(hi, np.float64)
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


class VehicleCloud:
    """One vehicle's height-filtered world-frame cloud, prepared once per frame for all its links.

    The live node has each vehicle in up to 2 (n - 1) links: transforming and filtering its cloud once,
    and keeping the coordinates as contiguous float64 columns for the VR test, is what brings the
    features of a frame near their floor (issue 13). ``link_features`` on two VehicleClouds gives
    exactly what ``extract_features`` gives on the same clouds (a test compares them on real frames).
    ``points`` [M, 3] is built from the columns only when asked for.
    """

    __slots__ = ("x", "y", "z", "_points")

    def __init__(self, points_world=None, config: FeatureConfig | None = None, filtered: bool = False,
                 columns=None):
        if columns is not None:       # (x, y, z) already filtered (features_kernel.prepare)
            self.x, self.y, self.z = columns
            self._points = None
            return
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        self._points = pts if filtered else height_filter(pts, config or FeatureConfig())
        self.x, self.y, self.z = (np.ascontiguousarray(self._points[:, i]) for i in range(3))

    @classmethod
    def from_scan(cls, points_sensor, pose, config: FeatureConfig):
        """From a scan's sensor-frame points and pose: sensor_to_world then height_filter, in one
        compiled pass where numba is ready (bit-identical; tests/test_scar_fast_features.py)."""
        from somv2v.scar import features_kernel as fk
        if fk.AVAILABLE:
            return cls(columns=fk.prepare(points_sensor, pose, config.h_ground_m, config.h_max_m))
        from somv2v.world.lidar import sensor_to_world
        pts = np.asarray(points_sensor)
        # the filter before the transform: the pose turns about z only, so a point's world z is exactly
        # its sensor z + the pose's z, and only the kept points (~1/3) are transformed
        keep = height_limits_mask(pts[:, 2].astype(np.float64) + float(pose[2]), config)
        return cls(sensor_to_world(pts[keep], pose), config, filtered=True)

    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            self._points = np.column_stack([self.x, self.y, self.z])
        return self._points

    def in_vr(self, tx, rx, major_axis: float) -> np.ndarray:
        # the arithmetic of in_vr, element for element (so the same points are kept)
        st = np.sqrt((self.x - tx[0]) ** 2 + (self.y - tx[1]) ** 2 + (self.z - tx[2]) ** 2)
        sr = np.sqrt((self.x - rx[0]) ** 2 + (self.y - rx[1]) ** 2 + (self.z - rx[2]) ** 2)
        return st + sr <= major_axis


def link_features(tx_cloud: VehicleCloud, rx_cloud: VehicleCloud, tx_pos, rx_pos,
                  config: FeatureConfig | None = None, layers=(), keep_points: bool = True) -> LinkFeatures:
    """``extract_features`` of one link from two prepared clouds (the live node's path).

    With numba (``features_kernel``) the points are visited in two fused, GIL-free passes, and the
    extra layers in a third (``specular.link_layers``, on the clouds' columns and VR masks); without
    it, by numpy. ``keep_points=False`` skips gathering the valid points (``valid_points`` is then
    empty): the node publishes only the maps and their count.
    """
    from somv2v.scar import features_kernel as fk
    cfg = config or FeatureConfig()
    layers = check_layers(layers)
    tx_pos, rx_pos = np.asarray(tx_pos, float), np.asarray(rx_pos, float)
    a = vr_major_axis(float(np.linalg.norm(rx_pos - tx_pos)), cfg)
    if not fk.AVAILABLE:
        pts = np.concatenate([tx_cloud.points[tx_cloud.in_vr(tx_pos, rx_pos, a)],
                              rx_cloud.points[rx_cloud.in_vr(tx_pos, rx_pos, a)]])
        return features_from_valid(pts, tx_pos, rx_pos, cfg, layers, around=(tx_cloud.points, rx_cloud.points))
    ma, na, *ea = fk.vr_box(tx_cloud, tx_pos, rx_pos, a)
    mb, nb, *eb = fk.vr_box(rx_cloud, tx_pos, rx_pos, a)
    n = na + nb
    lo = (min(ea[0], eb[0]), min(ea[1], eb[1]))
    hi = (max(ea[2], eb[2]), max(ea[3], eb[3]))
    box = box_of_extent(n, lo, hi, tx_pos, rx_pos, cfg)
    g = cfg.grid
    counts, height = fk.bin_points(((tx_cloud, ma), (rx_cloud, mb)), box, g)
    pts = (np.concatenate([tx_cloud.points[ma], rx_cloud.points[mb]]) if keep_points else np.zeros((0, 3)))
    maps = np.empty((n_channels(layers), g, g), np.float32)
    fk.maps3(counts, height, box, tx_pos, rx_pos, g, out=maps[:3])
    if layers:
        # the point layers straight from the two clouds' columns and VR masks: no gathered points
        fill_extra_layers(maps[3:], maps[0], box, tx_pos, rx_pos, layers,
                          ((tx_cloud.x, tx_cloud.y, ma, tx_cloud.z), (rx_cloud.x, rx_cloud.y, mb, rx_cloud.z)),
                          around=(tx_cloud.points, rx_cloud.points) if any(x in AROUND_LAYERS for x in layers)
                          else None)
    return LinkFeatures(maps=maps, box=box, valid_points=np.asarray(pts, np.float32), n_valid=int(n))


def extract_features(tx_points_world, rx_points_world, tx_pos, rx_pos,
                     config: FeatureConfig | None = None, layers=(), box=None) -> LinkFeatures:
    """The (3 + extra) x g x g ScaR input of one link (paper Sec. III-A, plus ``layers``).

    ``box`` (xmin, ymin, xmax, ymax) replaces the bounding box of the valid points (used by
    box-jitter augmentation); points outside it are dropped.
    """
    cfg = config or FeatureConfig()
    tx_pos, rx_pos = np.asarray(tx_pos, float), np.asarray(rx_pos, float)
    pts = valid_points(tx_points_world, rx_points_world, tx_pos, rx_pos, cfg)
    around = None
    if any(x in AROUND_LAYERS for x in check_layers(layers)):
        around = tuple(height_filter(np.asarray(c, np.float64).reshape(-1, 3), cfg)
                       for c in (tx_points_world, rx_points_world))
    return features_from_valid(pts, tx_pos, rx_pos, cfg, layers, box, around)


def features_from_valid(pts, tx_pos, rx_pos, cfg: FeatureConfig, layers=(), box=None, around=None) -> LinkFeatures:
    """Steps 5 on: box, grid and maps from the valid points [M, 3] (float64, world frame); ``around``: the
    link's two whole height-filtered clouds, for the ``sbr_wide`` layer."""
    layers = check_layers(layers)
    if box is None:
        box = bounding_box(pts, tx_pos, rx_pos, cfg)
    else:
        box = np.asarray(box, np.float64).reshape(4)
        pts = pts[cell_index(pts[:, :2], box, cfg.grid)[2]]
    g = cfg.grid
    ix, iy, _ = cell_index(pts[:, :2], box, g)
    flat = ix * g + iy
    counts = np.bincount(flat, minlength=g * g).reshape(g, g)
    height = np.zeros(g * g)
    if len(pts):
        np.maximum.at(height, flat, pts[:, 2])
    return _link_maps(counts, height.reshape(g, g), box, tx_pos, rx_pos, layers, pts, len(pts), around)


def _link_maps(counts, height, box, tx_pos, rx_pos, layers, pts, n_valid, around=None) -> LinkFeatures:
    """The maps from the binned points: counts [g, g], maximum height [g, g] (0 where empty)."""
    g = counts.shape[0]
    cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
    cx = box[0] + (np.arange(g) + 0.5) * cw
    cy = box[1] + (np.arange(g) + 0.5) * ch
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    dist = 0.5 * (np.hypot(gx - tx_pos[0], gy - tx_pos[1]) + np.hypot(gx - rx_pos[0], gy - rx_pos[1]))
    occupied = counts > 0
    fill = dist[occupied].max() if occupied.any() else dist.max()
    pos_enc = np.where(occupied, dist, fill)
    maps = np.stack([counts / (cw * ch), height, pos_enc]).astype(np.float32)
    if layers:
        maps = np.concatenate([maps, extra_layers(maps[0], box, tx_pos, rx_pos, layers, pts, around)])
    return LinkFeatures(maps=maps, box=box, valid_points=np.asarray(pts, np.float32), n_valid=int(n_valid))


def _cell_centres(box: np.ndarray, g: int):
    cw, ch = (box[2] - box[0]) / g, (box[3] - box[1]) / g
    cx = box[0] + (np.arange(g) + 0.5) * cw
    cy = box[1] + (np.arange(g) + 0.5) * ch
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    return gx, gy, cw, ch


def extra_layers(density: np.ndarray, box, tx_pos, rx_pos, layers, points=None, around=None) -> np.ndarray:
    """The extra layers [k, g, g] float32 of one link (see the module docstring).

    ``density`` is the link's density map (only ``> 0`` is used); the geometry goes through
    float32 first, as the shards store it, so the live and the offline layers are equal.
    ``points``: the link's valid points [M, 3] (Tx's, then Rx's), for the point layers; ``around``: the
    Tx's and the Rx's whole height-filtered clouds ([M, 3] each), for ``sbr_wide``.
    """
    layers = check_layers(layers)
    out = np.empty((n_channels(layers) - 3, density.shape[-1], density.shape[-1]), np.float32)
    clouds = None
    if points is not None:
        p = np.asarray(points, np.float32).reshape(-1, 3)
        clouds = ((p[:, 0].astype(np.float64), p[:, 1].astype(np.float64), np.ones(len(p), np.bool_),
                   p[:, 2].astype(np.float64)),)
    fill_extra_layers(out, density, box, tx_pos, rx_pos, layers, clouds, around)
    return out


def fill_extra_layers(out, density, box, tx_pos, rx_pos, layers, clouds=None, around=None) -> None:
    """``extra_layers`` into ``out`` [k, g, g], the valid points given as one or two clouds
    ((x, y, mask, z), ...): the masked points, cloud after cloud (the live node's VehicleCloud columns
    and VR masks, so it gathers no points); z is read only by the ray layers (the antennas' height band).

    All the layers take one compiled pass (``specular.link_layers``) once numba has it ready; before
    then, or without numba, ``numpy_extra_layers`` (the code the shipped model was trained with; the
    two agree to float32 rounding, tests/test_scar_fused_layers.py). Offline, ``fused_ready``
    compiles first, so training, evaluation and the live node take the same path bit for bit.
    """
    from somv2v.scar import raylaunch, specular
    layers = check_layers(layers)
    need = [x for x in layers if x in POINT_LAYERS]
    if need and clouds is None:
        raise SomError(f"the {'/'.join(need)} feature layers need the LiDAR points (stored shards hold only the maps)")
    first, c = {}, 0
    for name in layers:
        first[name], c = c, c + FEATURE_LAYERS[name]
    ready = specular.fused_ready()
    fused = [x for x in layers if x in specular.FUSED_LAYERS] if ready else []
    # the ray layers take the surface sums from the same compiled pass, so no points are gathered
    rays = [x for x in layers if x in raylaunch.RAY_LAYERS] if ready and clouds is not None else []
    g = out.shape[-1]
    sums = np.zeros((6, g * g)) if rays else None
    if fused or rays:
        specular.link_layers(clouds or (), box, tx_pos, rx_pos, {x: first[x] for x in fused}, out, density, sums)
    if rays:
        for name, v in raylaunch.sbr_layers_of_clouds(clouds, sums, box, tx_pos, rx_pos, g, rays).items():
            out[first[name]] = v
    wide = [x for x in layers if x in AROUND_LAYERS]
    if wide:   # one launch for all of them, one function on both paths: live and offline equal by construction
        if around is None:
            raise SomError(f"the {'/'.join(wide)} feature layers need the link's whole LiDAR clouds, "
                           "not only the VR's points")
        for name, v in raylaunch.sbr_wide_layers(around, box, tx_pos, rx_pos, g, wide).items():
            out[first[name]] = v
    rest = [x for x in layers if x not in fused and x not in rays and x not in AROUND_LAYERS]
    if rest:
        pts = None
        if clouds is not None and any(x in POINT_LAYERS for x in rest):
            # x, y, and z for the ray layers (the other point layers use x and y only)
            pts = np.column_stack([np.concatenate([c[k][c[2]] for c in clouds]) for k in (0, 1, 3)]).astype(np.float32)
        vals = numpy_extra_layers(density, box, tx_pos, rx_pos, rest, pts)
        c = 0
        for name in rest:
            k = FEATURE_LAYERS[name]
            out[first[name]:first[name] + k] = vals[c:c + k]
            c += k


def numpy_extra_layers(density: np.ndarray, box, tx_pos, rx_pos, layers, points=None) -> np.ndarray:
    """``extra_layers`` by numpy (and specular's kernels), the numpy twin of ``specular.link_layers``:
    the code that computed the shipped model's training inputs."""
    layers = check_layers(layers)
    if any(x in AROUND_LAYERS for x in layers):
        raise SomError(f"{[x for x in layers if x in AROUND_LAYERS]}: computed by extra_layers (it needs the whole clouds)")
    g = density.shape[-1]
    box = np.asarray(box, np.float32).astype(np.float64)
    tx = np.asarray(tx_pos, np.float32).astype(np.float64)
    rx = np.asarray(rx_pos, np.float32).astype(np.float64)
    gx, gy, cw, ch = _cell_centres(box, g)
    dt, dr = np.hypot(gx - tx[0], gy - tx[1]), np.hypot(gx - rx[0], gy - rx[1])
    out = []
    from somv2v.scar.raylaunch import RAY_LAYERS, sbr_layers
    rays = [x for x in layers if x in RAY_LAYERS]
    if rays:
        if points is None:
            raise SomError(f"the {'/'.join(rays)} feature layers need the LiDAR points (stored shards hold only the maps)")
        rays = sbr_layers(points, box, tx, rx, g, rays)  # one launch for both
    spec = [x for x in layers if x in ("specular", "specular2")]
    if spec:
        if points is None:
            raise SomError(f"the {'/'.join(spec)} feature layers need the LiDAR points (stored shards hold only the maps)")
        from somv2v.scar.specular import specular_layers
        spec = specular_layers(np.asarray(points, np.float32), box, tx, rx, g, spec)
    for name in layers:
        if name == "antennas":
            s2 = 2.0 * ANTENNA_SIGMA_CELLS**2
            bump = lambda p: np.exp(-(((gx - p[0]) / cw) ** 2 + ((gy - p[1]) / ch) ** 2) / s2)  # noqa: E731
            out.append(np.maximum(bump(tx), bump(rx)))
        elif name == "excess":
            out.append(dt + dr - np.hypot(*(rx[:2] - tx[:2])))
        elif name == "occupancy":
            out.append((np.asarray(density) > 0).astype(np.float64))
        elif name == "cell_size":
            out += [np.full((g, g), cw), np.full((g, g), ch)]
        elif name == "mirror":
            if points is None:
                raise SomError("the mirror feature layer needs the LiDAR points (stored shards hold only the maps)")
            # float32 points, as the point store keeps them (live and offline equal)
            out.append(mirror_residual(np.asarray(points, np.float32), box, tx, rx, g))
        elif name in ("specular", "specular2"):
            out.append(spec[name])
        elif name in RAY_LAYERS:
            out.append(rays[name])
    return np.stack(out).astype(np.float32)


def mirror_residual(points, box, tx, rx, g: int) -> np.ndarray:
    """|sin| of the angle between each cell's surface normal and the Tx/Rx bisector; 1 if < 3 points."""
    from somv2v.scar.specular import first_order_residual, surface_stats
    n, _, _, theta = surface_stats(points, box, g)
    return first_order_residual(n, theta, box, tx, rx, g)


def stack_layers(maps3: np.ndarray, boxes, tx_pos, rx_pos, layers, points=None, around=None) -> np.ndarray:
    """The network input [N, 3 + extra, g, g] from the stored paper maps [N, 3, g, g] of a dataset.

    ``points`` (a list of [M, 3] arrays, one per sample) only where a layer needs them; ``around`` (a
    list of (Tx cloud, Rx cloud) pairs, one per sample) only for ``sbr_wide``.
    """
    layers = check_layers(layers)
    maps3 = np.asarray(maps3, np.float32)
    if not layers:
        return maps3
    if points is None and any(x in POINT_LAYERS for x in layers):
        raise SomError(f"feature layers {[x for x in layers if x in POINT_LAYERS]} need the LiDAR points; "
                       f"the dataset shards hold only the paper's maps")
    extra = [extra_layers(maps3[i, 0], boxes[i], tx_pos[i], rx_pos[i], layers,
                          None if points is None else points[i], None if around is None else around[i])
             for i in range(len(maps3))]
    return np.concatenate([maps3, np.stack(extra)], axis=1)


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
