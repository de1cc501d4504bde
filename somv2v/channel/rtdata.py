"""Reading the ray-traced dataset (``somv2v dataset build``) for channel fitting and validation.

Per VTD: ``<root>/<vtd>/manifest.json`` and ``snap_NNNNN.npz`` (snapshot n at t = (n-1)/rate_hz).
Only the fields the channel model needs are read. Path gains are baseband
(``a * exp(-j 2 pi f_c tau)``, the channel model's convention); a shard written before the
convention was recorded (no ``gain_convention``: Sionna's passband ``paths.a``) is converted on
load, so model and reference always go through ``tvtf`` the same way (issue 11). Path classes (``path_class``: 0 LoS, 1 ground
reflection, 2 static, 3 via a vehicle) use the same codes as ``ChannelResult.kind``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from somv2v import FC
from somv2v.world.dataset import load_shard, read_manifest, shard_name

from .errors import ChannelDatasetError

SPLIT_CODES = {"train": 0, "val": 1, "test": 2}
_SNAP_RE = re.compile(r"snap_(\d{5})\.npz$")


@dataclass
class RTFrame:
    """Ray-traced paths of one link at one snapshot (a path set for ``tvtf``)."""
    t_s: float
    delay_s: np.ndarray
    gain: np.ndarray
    doppler_hz: np.ndarray
    kind: np.ndarray          # uint8: 0 LoS, 1 ground, 2 static, 3 dynamic
    vertices: np.ndarray      # float32 [P, D, 3]
    bounce_kind: np.ndarray   # uint8 [P, D] (0 none)
    fc_hz: float = FC
    vartheta: float = 0.0     # ray tracing at one frequency: no (f/fc)^vartheta factor


@dataclass
class LinkSnapshot:
    """Everything of one link at one snapshot: model inputs and ray-traced truth."""
    snapshot: int
    t_s: float
    density: np.ndarray       # [10, 10]
    box: np.ndarray           # [4]
    features: np.ndarray      # float32 [3, 80, 80]
    tx_pos: np.ndarray
    rx_pos: np.ndarray
    tx_vel: np.ndarray
    rx_vel: np.ndarray
    rt: RTFrame
    link_power: np.ndarray    # [4] ray-traced power by class (all paths, not only the stored ones)
    scatterers: np.ndarray    # [S, 3] ray-traced scatterers (the label's points)


class RTDataset:
    """One VTD directory of the ray-traced dataset."""

    def __init__(self, root: str | Path, vtd: str, scar=None):
        """``scar``: a ``somv2v.scar.infer.ScarModel``; when given, each link's density map is the
        model's prediction from the stored LiDAR features instead of the ray-traced label."""
        self.scar = scar
        self.root = Path(root)
        self.vtd = vtd
        self.dir = self.root / vtd
        mpath = self.dir / "manifest.json"
        if not mpath.exists():
            raise ChannelDatasetError(f"{mpath}: no manifest; build the dataset first (`somv2v dataset build`)")
        self.manifest = read_manifest(self.root, vtd)  # the dataset's own reader (clear error if unreadable)
        self.links = list(self.manifest.get("links", []))
        if not self.links:
            raise ChannelDatasetError(f"{mpath}: manifest lists no links")
        self.rate_hz = float(self.manifest.get("rate_hz", 10.0))
        self.split = np.asarray(self.manifest.get("split", []), np.int64)
        self.snapshots = sorted(int(m.group(1)) for p in self.dir.glob("snap_*.npz") if (m := _SNAP_RE.search(p.name)))
        if not self.snapshots:
            raise ChannelDatasetError(f"{self.dir}: no snapshot files (snap_NNNNN.npz)")
        self._cache: dict[int, dict] = {}
        self._clouds = None  # CloudSource, once a ScaR model's point layers need the LiDAR
        self.fc_hz = FC
        self.converted = 0    # legacy (passband) shards converted on load

    def split_of(self, snapshot: int) -> int:
        i = snapshot - 1
        return int(self.split[i]) if 0 <= i < self.split.size else -1

    def snapshots_in(self, split: str | None) -> list[int]:
        if split is None:
            return list(self.snapshots)
        code = SPLIT_CODES[split]
        return [s for s in self.snapshots if self.split_of(s) == code]

    def time_of(self, snapshot: int) -> float:
        return (snapshot - 1) / self.rate_hz

    def load(self, snapshot: int) -> dict:
        if snapshot in self._cache:
            return self._cache[snapshot]
        p = self.dir / shard_name(snapshot)
        d = load_shard(p)  # the dataset's own reader: a damaged file is named, not a traceback
        if "path_gain" in d and "path_delay" in d:
            from somv2v.world.relabel import convert_gains, shard_gain_convention
            if shard_gain_convention(d) != "baseband":
                d = convert_gains(d, self.fc_hz)
                self.converted += 1
        for k in ("labels", "boxes", "features", "tx_pos", "rx_pos", "tx_vel", "rx_vel",
                  "path_offsets", "path_delay", "path_gain", "path_doppler"):
            if k not in d:
                raise ChannelDatasetError(f"{p}: missing array {k!r}")
        if self.scar is not None:
            d["density_pred"] = self.scar.predict(self._scar_inputs(snapshot, d), d["boxes"])
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[snapshot] = d
        return d

    def _scar_inputs(self, snapshot: int, d: dict) -> np.ndarray:
        """The model's input for a shard: the stored paper maps plus the layers the model names
        (``ScarModel.layers``), computed as the live node does; layers that need the LiDAR points
        (``specular``...) get the snapshot's clouds regenerated from the dataset's scenario."""
        from somv2v.scar.features import POINT_LAYERS, height_filter, stack_layers, valid_points
        x = d["features"].astype(np.float32)
        layers = tuple(getattr(self.scar, "layers", ()))
        if not layers:
            return x
        pts = around = None
        if any(k in POINT_LAYERS for k in layers):
            from somv2v.errors import SomError
            from somv2v.scar.augment import CloudSource
            try:
                if self._clouds is None:
                    self._clouds = CloudSource(self.root, self.vtd)
                src = self._clouds
                clouds = src.clouds(snapshot)
            except (KeyError, TypeError, SomError) as e:
                need = [k for k in layers if k in POINT_LAYERS]
                raise ChannelDatasetError(
                    f"{self.dir}: the ScaR model's layers {need} need the LiDAR points, and this dataset cannot "
                    f"regenerate them ({type(e).__name__}: {e}); use --density labels or a model without them "
                    f"(somv2v/data/scar_fast.onnx)") from None
            pts = [valid_points(clouds[tx], clouds[rx], d["tx_pos"][i], d["rx_pos"][i], src.features)
                   for i, (tx, rx) in enumerate(src.links())]
            # the whole height-filtered clouds, as the point store keeps them (the sbr_wide layer)
            around = [tuple(height_filter(clouds[v], src.features).astype(np.float32) for v in (tx, rx))
                      for tx, rx in src.links()]
        return stack_layers(x, d["boxes"], d["tx_pos"], d["rx_pos"], layers, pts, around)

    def link(self, snapshot: int, li: int) -> LinkSnapshot:
        d = self.load(snapshot)
        o = d["path_offsets"]
        sl = slice(int(o[li]), int(o[li + 1]))
        if "path_class" in d:
            kind = d["path_class"][sl].astype(np.uint8)
        else:  # older shards: LoS = no interaction, everything else static
            kind = np.where((d["path_kind"][sl] > 0).any(1), 2, 0).astype(np.uint8)
        t = self.time_of(snapshot)
        rt = RTFrame(t_s=t, delay_s=d["path_delay"][sl].astype(np.float64), gain=d["path_gain"][sl],
                     doppler_hz=d["path_doppler"][sl].astype(np.float64), kind=kind,
                     vertices=d["path_vertices"][sl] if "path_vertices" in d else np.zeros((0, 0, 3)),
                     bounce_kind=d["path_kind"][sl] if "path_kind" in d else np.zeros((0, 0), np.uint8))
        if "scat_offsets" in d:
            so = d["scat_offsets"]
            scat = d["scatterers"][int(so[li]):int(so[li + 1])]
        else:
            scat = np.zeros((0, 3), np.float32)
        lp = d["link_power"][li] if "link_power" in d else np.bincount(kind, weights=np.abs(rt.gain) ** 2, minlength=4)[:4]
        dens = d["density_pred"] if "density_pred" in d else d["labels"]
        return LinkSnapshot(snapshot=snapshot, t_s=t, density=dens[li].astype(np.float64),
                            box=d["boxes"][li].astype(np.float64), features=d["features"][li].astype(np.float32),
                            tx_pos=d["tx_pos"][li].astype(np.float64), rx_pos=d["rx_pos"][li].astype(np.float64),
                            tx_vel=d["tx_vel"][li].astype(np.float64), rx_vel=d["rx_vel"][li].astype(np.float64),
                            rt=rt, link_power=np.asarray(lp, np.float64), scatterers=scat)


def available_vtds(root: str | Path) -> list[str]:
    root = Path(root)
    return [v for v in ("high", "medium", "low") if (root / v / "manifest.json").exists() and any((root / v).glob("snap_*.npz"))]


def contiguous_runs(snaps: list[int]) -> list[list[int]]:
    runs, cur = [], []
    for s in snaps:
        if cur and s != cur[-1] + 1:
            runs.append(cur)
            cur = []
        cur.append(s)
    if cur:
        runs.append(cur)
    return runs
