"""Point-level augmentation for ScaR training (issue 10, item 4).

The dataset shards store the paper's maps, the boxes, the antennas and every link's
scatterers, but not the LiDAR points. Maps alone can only be augmented exactly by the
square's symmetries (``train.dihedral_augment``: flips and 90-degree turns); an arbitrary
yaw changes the axis-aligned box, and with it every cell. So the points are regenerated:
the LiDAR simulation is deterministic (noise seeded per vehicle and snapshot), and the
manifest records the scenario, the LiDAR settings and the seed
(``regenerate_clouds``; a test checks that the regenerated clouds give back the stored
maps). ``PointStore`` holds each training snapshot's clouds and each sample's scatterers, and
``augment_link`` transforms a sample's world and recomputes features and label with the
same code as the dataset builder and the live node:
- yaw rotation by any angle about the link's midpoint, and a horizontal translation (the
  features are translation-invariant, so it only checks that they are);
- box jitter: each side of the bounding box moves out by up to ``box_jitter`` of its length
  (a larger, off-centre box: what a LiDAR that sees further would give);
- point dropout (each point dropped with a probability drawn up to ``dropout``: a sparser
  LiDAR) and Gaussian point noise (``noise_m``, a noisier one).
The label follows: the stored scatterers go through the same transform and are counted
on the new box (``scatterer_label``), so rotating the world rotates the label.
"""

from __future__ import annotations

import hashlib

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError
from somv2v.scar.features import FeatureConfig, extract_features, label_cell_area, scatterer_label, valid_points
from somv2v.world.dataset import read_manifest


@dataclass(frozen=True)
class PointAugment:
    prob: float = 0.5  # share of the samples of a batch that are augmented
    yaw_deg: float = 180.0  # yaw drawn uniformly in [-yaw_deg, yaw_deg]
    translate_m: float = 0.0
    box_jitter: float = 0.0
    dropout: float = 0.0
    noise_m: float = 0.0


def _yaw(points: np.ndarray, theta: float, centre: np.ndarray, shift: np.ndarray) -> np.ndarray:
    p = np.array(points, np.float64).reshape(-1, 3)
    c, s = np.cos(theta), np.sin(theta)
    x, y = p[:, 0] - centre[0], p[:, 1] - centre[1]
    p[:, 0] = c * x - s * y + centre[0] + shift[0]
    p[:, 1] = s * x + c * y + centre[1] + shift[1]
    return p


def transform_world(points, tx, rx, scatterers, theta: float, shift=(0.0, 0.0)):
    """Yaw ``theta`` (rad) about the Tx-Rx midpoint, then shift (m), for points, antennas and scatterers."""
    tx, rx = np.asarray(tx, np.float64), np.asarray(rx, np.float64)
    centre, shift = 0.5 * (tx[:2] + rx[:2]), np.asarray(shift, np.float64)
    return (_yaw(points, theta, centre, shift), _yaw(tx, theta, centre, shift)[0], _yaw(rx, theta, centre, shift)[0],
            _yaw(scatterers, theta, centre, shift))


def augment_link(points, tx, rx, scatterers, rng: np.random.Generator, aug: PointAugment,
                 fcfg: FeatureConfig | None = None, layers=()):
    """One augmented sample: (maps [C, g, g], label density [s, s], box [4])."""
    fcfg = fcfg or FeatureConfig()
    theta = np.radians(rng.uniform(-aug.yaw_deg, aug.yaw_deg)) if aug.yaw_deg else 0.0
    shift = rng.uniform(-aug.translate_m, aug.translate_m, 2) if aug.translate_m else np.zeros(2)
    p, t, r, sc = transform_world(points, tx, rx, scatterers, theta, shift)
    if aug.dropout:
        p = p[rng.random(len(p)) >= rng.uniform(0.0, aug.dropout)]
    if aug.noise_m:
        p = p + rng.normal(0.0, aug.noise_m, p.shape)
    f = extract_features(p, np.zeros((0, 3)), t, r, fcfg, layers)
    if aug.box_jitter:
        b = f.box
        w, h = b[2] - b[0], b[3] - b[1]
        j = rng.uniform(0.0, aug.box_jitter, 4) * np.array([w, h, w, h])
        f = extract_features(p, np.zeros((0, 3)), t, r, fcfg, layers, box=b + np.array([-1, -1, 1, 1]) * j)
    label, _ = scatterer_label(sc, f.box, t, r, fcfg)
    return f.maps, label, f.box


# ------------------------------------------------------------------------- the points


def _scenario_path(man: dict, scene: str) -> str:
    """The scenario file of a scene: the manifest's ``scenario``, or its ``scenes`` entry for ``scene``."""
    scenes = man.get("scenes")
    if scene and isinstance(scenes, dict) and scene in scenes:
        v = scenes[scene]
        return v if isinstance(v, str) else v["scenario"]
    if scene and isinstance(scenes, list):
        for v in scenes:
            if isinstance(v, dict) and v.get("name") == scene:
                return v["scenario"]
    if "scenario" not in man:
        raise DatasetError(f"the manifest names no scenario for scene {scene!r}: cannot regenerate its LiDAR")
    return man["scenario"]


class CloudSource:
    """Regenerates the LiDAR clouds (world frame) of a dataset's snapshots, as the builder made them."""

    def __init__(self, root: Path, vtd: str):
        self.root, self.vtd = Path(root), vtd
        self.man = read_manifest(root, vtd)
        cfg = self.man["config"]
        from somv2v.world.lidar import LidarConfig
        self.lidar_cfg = LidarConfig(**cfg["lidar"])
        self.lidar_seed = int(cfg.get("lidar_seed", 0))
        self.background_ends = int(cfg.get("background_ends", 0))  # the training scenes' extra links
        self.features = FeatureConfig(**cfg["features"])
        self._sims: dict[str, tuple] = {}

    def _sim(self, scene: str):
        if scene not in self._sims:
            from somv2v.world.lidar import LidarSimulator
            from somv2v.world.scenario import load_scenario
            from somv2v.world.scene import World
            path = _scenario_path(self.man, scene)
            if not Path(path).is_file():
                raise DatasetError(f"{path}: the dataset's scenario file is missing; point augmentation "
                                   f"regenerates the LiDAR from it")
            from somv2v.world.background_links import dataset_scenario
            sc = dataset_scenario(load_scenario(path), self.vtd, self.background_ends, self._role(scene))
            man, where = self._scene_manifest(scene)
            built = man.get("scenario_sha256") or self._scene_entry(scene).get("scenario_sha256")
            if built and hashlib.sha256(Path(path).read_bytes()).hexdigest() != built:
                # an edited world gave other clouds than the shards' features and labels were built from, without
                # a word (a review: the shipped model's held-out recall moved 77.4 -> 69.3 %); `dataset show` refused
                raise DatasetError(f"{path}: is not the scenario {where} was built from (checksum differs): the "
                                   f"LiDAR regenerated from it would not be the dataset's; restore it or rebuild")
            if man.get("links") and man["links"] != [ln.name for ln in sc.links]:
                # The clouds would be regenerated for other links than the shards hold: refuse.
                raise DatasetError(f"{where}: the manifest's links differ from what its "
                                   f"scenario file and build settings give (the scenario changed since the build?)")
            self._sims[scene] = (sc, LidarSimulator(World(sc, self.vtd), self.lidar_cfg, seed=self.lidar_seed))
        return self._sims[scene]

    def _scene_entry(self, scene: str) -> dict:
        """``scene``'s entry in a multi-scene dataset's scene list; {} in a single-scene dataset."""
        for v in self.man.get("scenes") or []:
            if isinstance(v, dict) and v.get("name") == scene:
                return v
        return {}

    def _scene_manifest(self, scene: str) -> tuple[dict, Path]:
        """The manifest that holds ``scene``'s shards, and its folder: the scene's own in a multi-scene
        dataset; the dataset's in a single-scene one (whose shards may still name a scene)."""
        root = self._scene_entry(scene).get("root")
        if root:
            return read_manifest(Path(root), self.vtd), Path(root) / self.vtd
        return self.man, self.root / self.vtd

    def _role(self, scene: str) -> str:
        """The scene's role, as the build saw it (a training scene's links include background ones)."""
        entry = self._scene_entry(scene)
        return entry.get("role", "train") if entry else self.man.get("role", "train")

    def links(self, scene: str = "") -> list[tuple[str, str]]:
        """(tx, rx) of each link of the scene's shards, in shard order."""
        sc, _ = self._sim(scene)
        return [(ln.tx, ln.rx) for ln in sc.links]

    def clouds(self, snapshot: int, scene: str = "") -> dict[str, np.ndarray]:
        from somv2v.world.lidar import sensor_to_world
        sc, sim = self._sim(scene)
        out = {}
        for v in sc.link_vehicles():
            s = sim.scan(v, snapshot)
            out[v] = sensor_to_world(s.points, s.pose)
        return out


class PointStore:
    """The LiDAR of every sample of a split (same order as the split's arrays) and its scatterers.

    Keeps each snapshot's height-filtered cloud per vehicle once (float32), not each link's
    valid points: 18 links share 6 clouds, which is ~3x less memory on the crossroad.
    ``valid(i)`` gives sample i's valid points (VR filter on demand).
    """

    def __init__(self, clouds: list, sample_clouds: list, scatterers: list, fcfg: FeatureConfig, split: dict):
        self.clouds, self.sample_clouds = clouds, sample_clouds  # [{vehicle: cloud}], per sample (group, tx, rx)
        self.scatterers, self.fcfg, self.split = scatterers, fcfg, split
        self._extra = {}  # (sample, layers) -> extra layers: deterministic, so computed once

    def valid(self, i: int) -> np.ndarray:
        g, tx, rx = self.sample_clouds[i]
        c = self.clouds[g]
        return valid_points(c[tx], c[rx], self.split["tx_pos"][i], self.split["rx_pos"][i], self.fcfg)

    def around(self, i: int) -> tuple:
        """Sample i's two whole height-filtered clouds (Tx's, Rx's), for the ``sbr_wide`` layer."""
        g, tx, rx = self.sample_clouds[i]
        return self.clouds[g][tx], self.clouds[g][rx]

    def extra_layers(self, i: int, layers: tuple) -> np.ndarray:
        """Sample i's extra layers [k, g, g] float32, as ``features.stack_layers`` gives them; kept."""
        key = (i, layers)
        x = self._extra.get(key)
        if x is None:
            from somv2v.scar.features import extra_layers
            sp = self.split
            x = extra_layers(np.asarray(sp["features"][i, 0], np.float32), sp["boxes"][i], sp["tx_pos"][i],
                             sp["rx_pos"][i], layers, self.valid(i), self.around(i))
            self._extra[key] = x
        return x

    def nbytes(self) -> int:
        return sum(c.nbytes for cl in self.clouds for c in cl.values())

    @classmethod
    def build(cls, root: Path, vtds: list[str], split: dict, progress: bool = False) -> "PointStore":
        from somv2v.scar.features import height_filter
        n = len(split["labels"])
        sample_clouds, scat, clouds = [None] * n, [None] * n, []
        sources = {}
        groups = {}
        for i in range(n):
            groups.setdefault((int(split["vtd"][i]), str(split["scene"][i]), int(split["snapshot"][i])), []).append(i)
        fcfg = None
        for k, ((iv, scene, snap), idx) in enumerate(sorted(groups.items())):
            vtd = vtds[iv]
            if vtd not in sources:
                sources[vtd] = CloudSource(root, vtd)
            src = sources[vtd]
            fcfg = src.features
            links = src.links(scene)
            clouds.append({v: height_filter(c, fcfg).astype(np.float32) for v, c in src.clouds(snap, scene).items()})
            with np.load(split["shard"][idx[0]]) as sh:
                z = (sh["scat_offsets"], sh["scatterers"])
            for i in idx:
                li = int(split["link"][i])
                sample_clouds[i] = (len(clouds) - 1, *links[li])
                scat[i] = z[1][z[0][li]:z[0][li + 1]]
            if progress and k % 50 == 0:
                print(f"points: {k + 1}/{len(groups)} snapshots regenerated", flush=True)
        return cls(clouds, sample_clouds, scat, fcfg or FeatureConfig(), split)

    def augment_batch(self, idx, x: np.ndarray, y: np.ndarray, rng: np.random.Generator, aug: PointAugment,
                      layers=(), target: str = "density"):
        """Replace a random ``aug.prob`` share of the batch ``idx`` by augmented samples; returns (x, y)."""
        x, y = x.copy(), np.array(y, np.float32, copy=True)
        for j, i in enumerate(np.atleast_1d(idx)):
            if rng.random() >= aug.prob:
                continue
            maps, label, box = augment_link(self.valid(i), self.split["tx_pos"][i], self.split["rx_pos"][i],
                                            self.scatterers[i], rng, aug, self.fcfg, layers)
            x[j] = maps
            y[j] = label * label_cell_area(box, label.shape[-1]) if target == "count" else label
        return x, y
