"""`somv2v dataset relabel`: recompute the scatterers and labels of a built dataset from its
stored paths, without ray tracing again.

Exactness: a shard stores each link's ``store_paths`` (128) strongest paths. A selection of
at most ``scat_max_paths`` (64) paths of any kind is always inside them. The specular
selection can reach below the 128th path only on a link whose stored list was truncated while
its weakest stored path is still inside the 40 dB range; such links are counted and reported
("possibly incomplete"), never silently relabelled. On the crossroad dataset there are none
(and 6 high-VTD snapshots re-traced from scratch gave identical labels).

Resumable: each shard records ``label_paths``; shards already in the target definition are
skipped, each rewrite is atomic, and the manifest switches to the new definition last.

Gain convention (issue 11): a shard without ``gain_convention`` holds Sionna's passband
``paths.a``; relabelling also converts its ``path_gain`` to the baseband convention
(``a * exp(-j 2 pi f_c tau)``, ``world.raytrace.GAIN_CONVENTION``) and records it, and the manifest
gets ``gain_convention`` last. A dataset whose labels are already current is still converted.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError
from somv2v.scar.features import FeatureConfig, scatterer_label
from somv2v.world.dataset import load_shard, read_manifest, shard_paths, write_shard
from somv2v.world.raytrace import GAIN_CONVENTION, LEGACY_GAIN_CONVENTION, LinkPaths, baseband_gain
from somv2v.world.scatterers import SCATTERER_PATHS, scatterers_from_paths


def truncation_may_hide(power: np.ndarray, store_paths: int, dynamic_range_db: float) -> bool:
    """Could a path weaker than the ``store_paths`` strongest still be inside the range?"""
    p = np.asarray(power)
    return len(p) >= store_paths and np.sort(p)[-store_paths] >= p.max() * 10 ** (-dynamic_range_db / 10)


def shard_label_paths(z: dict) -> str:
    """The scatterer definition a shard's labels follow (shards before the field: "all")."""
    return str(z["label_paths"]) if "label_paths" in z else "all"


def shard_gain_convention(z: dict) -> str:
    """The convention of a shard's ``path_gain`` (shards before the field: Sionna's passband ``a``)."""
    return str(z["gain_convention"]) if "gain_convention" in z else LEGACY_GAIN_CONVENTION


def convert_gains(z: dict, fc_hz: float) -> dict:
    """A shard's arrays with ``path_gain`` in the baseband convention (a copy; unchanged if already)."""
    if shard_gain_convention(z) == GAIN_CONVENTION:
        return z
    out = dict(z)
    out["path_gain"] = baseband_gain(z["path_gain"], z["path_delay"], fc_hz)
    out["gain_convention"] = np.str_(GAIN_CONVENTION)
    return out


def relabel_arrays(z: dict, cfg: dict, ground_index: int, which: str) -> tuple[dict, int]:
    """New labels and scatterers of one shard; returns (arrays, possibly incomplete links)."""
    fcfg = FeatureConfig(**cfg["features"])
    labels, scats, objs, incomplete = [], [], [], 0
    for i in range(len(z["boxes"])):
        lp = LinkPaths.of_shard_link(z, i)
        if which == "specular" and truncation_may_hide(lp.power, cfg["store_paths"], cfg["scat_dynamic_range_db"]):
            incomplete += 1
        pts, ob = scatterers_from_paths(lp, ground_index, cfg["scat_max_paths"], cfg["scat_dynamic_range_db"],
                                        return_objects=True, which=which)
        lab, _ = scatterer_label(pts, z["boxes"][i].astype(np.float64), z["tx_pos"][i].astype(np.float64),
                                 z["rx_pos"][i].astype(np.float64), fcfg)
        labels.append(lab)
        scats.append(pts.reshape(-1, 3))
        objs.append(ob)
    out = dict(z)
    out["labels"] = np.stack(labels).astype(np.float32)
    out["scat_offsets"] = np.concatenate([[0], np.cumsum([len(s) for s in scats])]).astype(np.int64)
    out["scatterers"] = np.concatenate(scats).astype(np.float32)
    out["scat_object"] = np.concatenate(objs).astype(np.int32)
    out["label_paths"] = np.str_(which)
    return out, incomplete


def _relabel_one(args) -> tuple[int, int]:
    path, cfg, ground, which, fc = args
    z = load_shard(Path(path))
    if shard_label_paths(z) == which and shard_gain_convention(z) == GAIN_CONVENTION:
        return 0, 0
    arr, incomplete = relabel_arrays(convert_gains(z, fc), cfg, ground, which)
    write_shard(Path(path), arr)
    return 1, incomplete


def _frequency_hz(man: dict) -> float:
    """Carrier of a dataset: its scenario's ``frequency_hz`` when the file is readable, else 28 GHz."""
    from somv2v import FC
    try:
        from somv2v.world.scenario import load_scenario
        return float(load_scenario(man["scenario"]).frequency_hz)
    except Exception:  # noqa: BLE001 - the scenario file moved: the project's only carrier
        return FC


def relabel_dataset(root: Path, vtds: list[str], which: str = "specular", workers: int = 2,
                    progress: bool = True) -> dict:
    """Relabel every shard of ``vtds`` to the ``which`` scatterer definition."""
    import multiprocessing as mp

    from tqdm import tqdm

    if which not in SCATTERER_PATHS:
        raise DatasetError(f"--paths {which!r}: expected one of {', '.join(SCATTERER_PATHS)}")
    if which == "specular+diffuse":
        raise DatasetError("--paths specular+diffuse sums the diffuse power of every ray-traced path, and a shard "
                           "stores only the strongest; rebuild the dataset instead")
    stats = {"rewritten": 0, "skipped": 0, "possibly_incomplete_links": 0, "by_vtd": {}}
    for vtd in vtds:
        man = read_manifest(root, vtd)
        cfg = man["config"]
        if "ground" not in man["objects"]:
            raise DatasetError(f"{Path(root) / vtd}/manifest.json: no 'ground' object")
        ground = man["objects"].index("ground")
        files = shard_paths(root, vtd)
        if not files:
            raise DatasetError(f"{Path(root) / vtd}: no shards to relabel")
        fc = _frequency_hz(man)
        jobs = [(str(f), cfg, ground, which, fc) for f in files]
        done = inc = 0
        # spawned, not forked: the calling process may hold threads (numba's background loads, a test runner's
        # watchdog), and a forked child inherits their locks held (it deadlocked a CI run); one worker runs here
        pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
        try:
            results = pool.imap_unordered(_relabel_one, jobs, chunksize=8) if pool else map(_relabel_one, jobs)
            for d, i in tqdm(results, total=len(jobs), desc=f"relabel {vtd}", unit="snap", disable=not progress):
                done += d
                inc += i
        except BaseException:
            if pool is not None:
                pool.terminate()  # Ctrl-C or a bad shard: do not wait for the other workers' shards
            raise
        finally:
            if pool is not None:
                pool.close()
                pool.join()
        man["config"]["scat_paths"] = which
        man["gain_convention"] = GAIN_CONVENTION
        mpath = Path(root) / vtd / "manifest.json"
        tmp = mpath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(man))
        os.replace(tmp, mpath)
        stats["rewritten"] += done
        stats["skipped"] += len(jobs) - done
        stats["possibly_incomplete_links"] += inc
        stats["by_vtd"][vtd] = {"rewritten": done, "skipped": len(jobs) - done, "possibly_incomplete_links": inc}
    return stats
