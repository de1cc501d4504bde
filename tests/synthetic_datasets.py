"""Synthetic (no ray tracing) datasets for the review tests of the offline ML CLI (the offline ML CLI tests).

A dataset in the format of somv2v/world/dataset.py: ROOT/<vtd>/manifest.json and snap_NNNNN.npz shards with the
arrays training and evaluation read. Built in milliseconds, so a test can train one tiny epoch on it."""
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

LINKS = ["Car1-Car2", "Car2-Car1"]


def write_single_scene(root: Path, vtd: str = "low", split=(0, 0, 0, 0, 1, 1, 2, 2), seed: int = 0,
                       scene: str | None = None) -> Path:
    """A single-scene dataset of len(split) snapshots x 2 links (split: 0 train, 1 val, 2 test per snapshot)."""
    from somv2v.world.dataset import BuildConfig, shard_name
    rng = np.random.default_rng(seed)
    d = Path(root) / vtd
    d.mkdir(parents=True, exist_ok=True)
    man = {"format_version": 1, "vtd": vtd, "snapshots": len(split), "rate_hz": 10.0, "links": LINKS,
           "config": asdict(BuildConfig()), "role": "train", "split": list(split)}
    if scene:
        man["scene"] = scene
    (d / "manifest.json").write_text(json.dumps(man))
    n = len(LINKS)
    for s in range(1, len(split) + 1):
        feats = np.zeros((n, 3, 80, 80), np.float16)
        feats[:, 0] = (rng.random((n, 80, 80)) < 0.05) * rng.random((n, 80, 80)) * 50
        feats[:, 1] = (feats[:, 0] > 0) * 4.0
        feats[:, 2] = np.linspace(0, 100, 80)[None, None, :]
        labels = ((rng.random((n, 10, 10)) < 0.1) * 0.01).astype(np.float32)
        arrays = {"features": feats, "labels": labels,
                  "boxes": np.tile(np.array([0.0, 0.0, 50.0, 50.0], np.float32), (n, 1)),
                  "tx_pos": np.array([[5.0, 25.0, 1.8], [45.0, 25.0, 1.8]], np.float32),
                  "rx_pos": np.array([[45.0, 25.0, 1.8], [5.0, 25.0, 1.8]], np.float32),
                  "tx_vel": np.ones((n, 3), np.float32), "rx_vel": np.ones((n, 3), np.float32),
                  "n_valid": np.full(n, 100, np.int32), "snapshot": np.int32(s)}
        np.savez_compressed(d / shard_name(s), **arrays)
    return Path(root)


def write_multi_scene(root: Path, scenes=(("sA", "train"),), vtd: str = "low") -> Path:
    """A multi-scene root (scenes.json + one synthetic single-scene dataset per scene)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    index = {"format_version": 1, "every": 1, "vtds": [vtd], "scenes": []}
    for i, (name, role) in enumerate(scenes):
        split = (0, 0, 0, 0, 1, 1, 2, 2) if role == "train" else (("train", "val", "test").index(role),) * 4
        write_single_scene(root / name, vtd, split, seed=i, scene=name)
        index["scenes"].append({"name": name, "scenario": f"/nonexistent/{name}.yaml", "role": role,
                                "kind": "crossroad", "scenario_sha256": "0" * 64})
    (root / "scenes.json").write_text(json.dumps(index))
    return root
