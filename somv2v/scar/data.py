"""ScaR samples of a dataset split, for training and evaluation (issue 10).

Reads only the arrays it needs from each shard (``np.load`` decompresses members lazily),
and adds what ``somv2v.world.dataset.load_samples`` does not give:
- the antennas' positions and velocities (moving / static links, the extra feature layers);
- the scene of each sample: a shard's ``scene`` (a string, per shard or per link) when the
  dataset has several scenes; a dataset without it is one scene, named "";
- the split of a shard from the manifest's per-snapshot assignment (one scene), or, where
  the manifest sets ``shard_splits`` or has no per-snapshot list (held-out scenes), from
  the shard's own ``split`` entry (a split name or index). Shards of other splits are not
  opened when the manifest decides;
- reverse-link handling (``reverse_links``) and sub-sampling of frozen stretches
  (``thin_frozen``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError, EmptySplitError, SomError
from somv2v.world.dataset import is_multiscene, per_scene, read_manifest, shard_paths
from somv2v.world.split import SPLITS

ARRAYS = ("features", "labels", "boxes", "tx_pos", "rx_pos", "tx_vel", "rx_vel")
REVERSE = ("keep", "drop", "max", "mean")  # what to do with the B->A twin of an A->B sample
STATIC_SPEED_MPS = 0.1  # below this an antenna stands still


def _manifest_split(man: dict, snapshot: int) -> int | None:
    """The split of a snapshot from the manifest, or None where the shards carry their own."""
    if man.get("shard_splits") or not isinstance(man.get("split"), list):
        return None
    return int(man["split"][snapshot - 1])


def _shard_split(z) -> int:
    if "split" not in z.files:
        raise DatasetError("a shard of a dataset whose manifest has no per-snapshot split carries no split")
    v = z["split"].item() if z["split"].ndim == 0 else z["split"].reshape(-1)[0]
    return SPLITS.index(v) if isinstance(v, str) else int(v)


def _scene(z, n_links: int) -> np.ndarray:
    if "scene" not in z.files:
        return np.full(n_links, "", dtype=object)
    s = z["scene"]
    return np.full(n_links, str(s.item()), dtype=object) if s.ndim == 0 else s.astype(str).astype(object)


def load_split(root: Path, vtds: list[str], split: str, stride: int = 1, keys=ARRAYS, opened: list | None = None
               ) -> dict:
    """The samples of ``split`` over ``vtds``: the arrays in ``keys`` plus snapshot, link, vtd, scene, shard.

    ``opened``, if given, collects the path of every shard whose arrays were read (the test
    that model selection never reads the test split uses it).
    """
    if split not in SPLITS:
        raise SomError(f"unknown split {split!r} (have {', '.join(SPLITS)})")
    if is_multiscene(root):  # ROOT/<scene>/<vtd>/...: each scene is a single-scene dataset
        parts = per_scene(root, vtds, lambda d: load_split(d, vtds, split, stride, keys, opened))
        if not parts:
            raise EmptySplitError(f"{root} ({', '.join(vtds)}): no shards in split {split}")
        for _, sc, z in parts:
            z["scene"] = np.full(len(z["snapshot"]), sc["name"], dtype=object)
        return {k: np.concatenate([z[k] for _, _, z in parts]) for k in parts[0][2]}
    want = SPLITS.index(split)
    parts = {k: [] for k in keys}
    meta = {"snapshot": [], "link": [], "vtd": [], "scene": [], "shard": []}
    for iv, vtd in enumerate(vtds):
        man = read_manifest(root, vtd)
        n_links = len(man["links"])
        for pos, p in enumerate(shard_paths(root, vtd)):
            s = int(p.stem.split("_")[-1])
            if stride > 1 and pos % stride:
                continue  # by position: a sub-sampled build's snapshots need not be multiples
            ms = _manifest_split(man, s)
            if ms is not None and ms != want:
                continue  # never opened: selection must not even read a test shard's header
            try:
                with np.load(p) as z:
                    if ms is None and _shard_split(z) != want:
                        continue
                    if opened is not None:
                        opened.append(p)
                    missing = [k for k in keys if k not in z.files]
                    if missing:
                        raise DatasetError(f"{p}: has no {', '.join(missing)} (rebuild the dataset)")
                    for k in keys:
                        parts[k].append(z[k])
                    meta["scene"].append(_scene(z, n_links))
            except DatasetError:
                raise
            except Exception as e:  # a damaged file is named, not a traceback
                raise DatasetError(f"{p}: unreadable shard ({e}); delete it and rerun the build") from None
            meta["shard"].append(np.full(n_links, str(p), dtype=object))
            meta["snapshot"].append(np.full(n_links, s))
            meta["link"].append(np.arange(n_links))
            meta["vtd"].append(np.full(n_links, iv))
    if not meta["snapshot"]:
        raise EmptySplitError(f"{root} ({', '.join(vtds)}): no shards in split {split}")
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out.update({k: np.concatenate(v) for k, v in meta.items()})
    return out


def select(data: dict, keep: np.ndarray) -> dict:
    return {k: v[keep] for k, v in data.items()}


def static_links(data: dict, speed: float = STATIC_SPEED_MPS) -> np.ndarray:
    """Samples whose Tx and Rx both stand still (from the stored antenna velocities)."""
    return (np.linalg.norm(data["tx_vel"], axis=1) < speed) & (np.linalg.norm(data["rx_vel"], axis=1) < speed)


def _groups(data: dict):
    """Sample indices of each (vtd, scene, snapshot)."""
    key = np.array([f"{v}\x00{sc}\x00{s}" for v, sc, s in zip(data["vtd"], data["scene"], data["snapshot"])])
    _, inv = np.unique(key, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    bounds = np.flatnonzero(np.diff(inv[order])) + 1
    return np.split(order, bounds)


def reverse_links(data: dict, mode: str = "keep") -> tuple[dict, dict]:
    """Drop or merge the B->A twin of each A->B sample of the same snapshot.

    Twins are found by their antennas (Tx of one = Rx of the other). The ray-traced paths are
    reciprocal, so the label should be too, but 5-12 % of the twins' labels differ (issue 10,
    finding 3): ``max`` merges them into the per-cell maximum (the union of the two
    scatterer sets where they overlap), ``mean`` into the mean; ``drop`` keeps A->B's label.
    Only twins with identical features and boxes are merged. Returns (data, counts).
    """
    if mode not in REVERSE:
        raise SomError(f"unknown reverse-link mode {mode!r} (have {', '.join(REVERSE)})")
    stats = {"pairs": 0, "label_differs": 0, "features_differ": 0}
    if mode == "keep":
        return data, stats
    drop = np.zeros(len(data["labels"]), bool)
    labels = data["labels"].copy()
    for idx in _groups(data):
        ends = {(tuple(data["tx_pos"][i]), tuple(data["rx_pos"][i])): i for i in idx}
        for i in idx:
            if drop[i]:
                continue
            j = ends.get((tuple(data["rx_pos"][i]), tuple(data["tx_pos"][i])))
            if j is None or j == i or drop[j] or j < i:
                continue
            if not (np.array_equal(data["features"][i], data["features"][j])
                    and np.array_equal(data["boxes"][i], data["boxes"][j])):
                stats["features_differ"] += 1
                continue
            stats["pairs"] += 1
            stats["label_differs"] += int(not np.array_equal(labels[i], labels[j]))
            if mode == "max":
                labels[i] = np.maximum(labels[i], labels[j])
            elif mode == "mean":
                labels[i] = 0.5 * (labels[i] + labels[j])
            drop[j] = True
    out = dict(data)
    out["labels"] = labels
    return select(out, ~drop), stats


def frozen_snapshots(data: dict, speed: float = STATIC_SPEED_MPS) -> np.ndarray:
    """Per sample: True when every antenna of its (vtd, scene, snapshot) stands still."""
    st = static_links(data, speed)
    frozen = np.zeros(len(st), bool)
    for idx in _groups(data):
        frozen[idx] = st[idx].all()
    return frozen


def thin_frozen(data: dict, keep_every: int = 1, speed: float = STATIC_SPEED_MPS) -> tuple[dict, int]:
    """Keep every ``keep_every``-th snapshot of each run of frozen snapshots (all vehicles standing).

    A frozen run repeats the same geometry with fresh LiDAR noise only, so it weighs in the
    loss as many times as it lasts. A run is a sequence of frozen snapshots that follow each
    other among the stored snapshots of a (VTD, scene): a dataset built with ``--every 50``
    stores snapshots 1351, 1401, 1451, and three frozen ones there are one run (counting only
    snapshot numbers 1 apart made every such run one snapshot long, so nothing was thinned).
    Returns (data, samples dropped).
    """
    if keep_every < 1:
        raise SomError("the frozen-stretch stride must be >= 1")
    if keep_every == 1:
        return data, 0
    frozen = frozen_snapshots(data, speed)
    keep = np.ones(len(frozen), bool)
    for v in np.unique(data["vtd"]):
        for sc in np.unique(data["scene"][data["vtd"] == v]):
            m = (data["vtd"] == v) & (data["scene"] == sc)
            snaps = np.unique(data["snapshot"][m])  # the stored snapshots, in order
            is_frozen = np.isin(snaps, data["snapshot"][m & frozen])
            if not is_frozen.any():
                continue
            # runs of frozen snapshots that follow each other in the stored order; the position
            # within the run decides
            run_start = is_frozen & ~np.r_[False, is_frozen[:-1]]
            k = np.arange(len(snaps))
            pos = k - np.maximum.accumulate(np.where(run_start, k, 0))
            dropped = snaps[is_frozen & (pos % keep_every != 0)]
            keep &= ~(m & np.isin(data["snapshot"], dropped))
    return select(data, keep), int((~keep).sum())
