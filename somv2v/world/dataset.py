"""The ScaR dataset: LiDAR features and ray-traced labels and paths, per VTD and snapshot.

Layout of a dataset directory ``ROOT``::

    ROOT/<vtd>/manifest.json        settings, links, object names, split (written first)
    ROOT/<vtd>/snap_00001.npz       one compressed file per snapshot, all links of it

Each shard holds, for its L links (order = manifest["links"]):
``features`` float16 [L,3,80,80], ``labels`` float32 [L,10,10] (scatterer density, 1/m^2),
``boxes`` float32 [L,4], ``tx_pos``/``rx_pos`` float32 [L,3] (antennas, world frame),
``tx_vel``/``rx_vel`` float32 [L,3] (m/s), ``n_valid`` int32 [L] (valid LiDAR points),
``link_power`` float64 [L,4] (received power of all ray-traced paths by class: LoS, ground
reflection, static, dynamic), the strongest ``store_paths`` paths as ragged arrays
(``path_offsets`` int64 [L+1], ``path_delay`` float64, ``path_gain`` complex64,
``path_doppler`` float32, ``path_kind`` uint8 [P,D], ``path_vertices`` float32 [P,D,3],
``path_object`` int32 [P,D], ``path_class`` uint8 [P]) and the scatterers
(``scat_offsets`` int64 [L+1], ``scatterers`` float32 [S,3], ``scat_object`` int32 [S]).

A multi-scene dataset (``somv2v dataset build --scenarios ...``) holds one such directory
per scene, ``ROOT/<scene>/<vtd>/...``, and ``ROOT/scenes.json`` listing the scenes and
their roles: a ``train`` scene is split into train / val / test blocks like a single-scene
dataset; a ``val`` or ``test`` scene is held out whole (every snapshot in that split), so a
test layout is never trained or selected on. ``load_samples`` and ``read_manifest`` take
either kind of root; each scene directory is itself a valid single-scene dataset.

A shard is written to a temporary name and renamed, so an interrupted build leaves only
complete shards, and a rerun skips them (resume). Results do not depend on the number of
workers: the LiDAR noise is seeded per (vehicle, snapshot) and the ray tracer is
deterministic.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import queue
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError, EmptySplitError
from somv2v.process import die_with_parent
from somv2v.scar.features import FeatureConfig, extract_features, scatterer_label
from somv2v.world.lidar import LidarConfig, LidarSimulator, sensor_to_world
from somv2v.world.background_links import dataset_scenario
from somv2v.world.scenario import Scenario, load_scenario
from somv2v.world.scene import World
from somv2v.world.split import SPLITS, split_assignment

FORMAT_VERSION = 1
PATH_CLASSES = ("los", "ground", "static", "dynamic")


@dataclass
class BuildConfig:
    lidar: LidarConfig = field(default_factory=LidarConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    rt_max_depth: int = 3  # specular paths to depth 3: twice the scatterers of depth 2, as stable (docs/world/label.md)
    rt_samples_per_src: int = 50_000
    rt_seed: int = 7
    scat_max_paths: int = 64
    scat_dynamic_range_db: float = 40.0
    scat_paths: str = "specular"  # which paths give scatterers: "specular" or "all" (see world.scatterers)
    store_paths: int = 128
    split_block: int = 50
    split_guard: int = 5
    split_seed: int = 0
    lidar_seed: int = 0
    # Background vehicles per VTD used as extra link ends in the training scenes
    # (world.background_links); 0: each scene's own links only.
    background_ends: int = 0


def _config_dict(cfg: BuildConfig) -> dict:
    """The manifest's ``config``. ``background_ends`` is written only when set, so that the
    manifests of datasets built before it existed still match a rerun (resume)."""
    d = asdict(cfg)
    if not d["background_ends"]:
        del d["background_ends"]
    return d


def shard_name(snapshot: int) -> str:
    return f"snap_{snapshot:05d}.npz"


def path_class(kind: np.ndarray, obj: np.ndarray, vehicle_ids: np.ndarray, ground_index: int = 0) -> np.ndarray:
    """Class of each path: 0 LoS, 1 ground reflection only, 2 via static objects, 3 via a vehicle."""
    has = kind > 0
    n_int = has.sum(1)
    on_vehicle = (np.isin(obj, vehicle_ids) & has).any(1)
    only_ground = ((obj == ground_index) | ~has).all(1) & (n_int > 0)
    cls = np.full(len(kind), 2, np.uint8)
    cls[on_vehicle] = 3
    cls[only_ground] = 1
    cls[n_int == 0] = 0
    return cls


ROLES = ("train", "val", "test")


def role_split(n_snapshots: int, cfg: BuildConfig, role: str) -> np.ndarray:
    """Per-snapshot split of a scene: the block split for a training scene, all val or all
    test for a held-out one."""
    if role not in ROLES:
        raise DatasetError(f"scene role {role!r}: expected one of {', '.join(ROLES)}")
    if role == "train":
        return split_assignment(n_snapshots, cfg.split_block, cfg.split_guard, cfg.split_seed)
    return np.full(n_snapshots, SPLITS.index(role), dtype=np.int64)


def _manifest(scenario: Scenario, vtd: str, cfg: BuildConfig, world: World, role: str = "train") -> dict:
    return {
        "format_version": FORMAT_VERSION,
        "scenario": str(scenario.path),
        "scenario_sha256": hashlib.sha256(Path(scenario.path).read_bytes()).hexdigest(),
        "vtd": vtd,
        "snapshots": scenario.snapshots,
        "rate_hz": scenario.rate_hz,
        "links": [ln.name for ln in scenario.links],
        "streets": [ln.street for ln in scenario.links],
        "objects": world.object_names,
        "vehicles": list(world.vehicles),
        "config": _config_dict(cfg),
        "scene": scenario.name,
        "scene_kind": scenario.kind,
        "role": role,
        "gain_convention": "baseband",  # path_gain = a*exp(-j2pi f_c tau) (world.raytrace.GAIN_CONVENTION)
        "split": role_split(scenario.snapshots, cfg, role).tolist(),
    }


_SETTINGS_KEYS = ("format_version", "scenario_sha256", "vtd", "snapshots", "links", "objects", "config", "role")


class SnapshotBuilder:
    """Everything needed to turn one snapshot of one VTD into a shard (one per worker)."""

    def __init__(self, scenario: Scenario, vtd: str, cfg: BuildConfig, role: str = "train"):
        from somv2v.world.raytrace import RayTracer, RTConfig  # Sionna only where RT is needed
        scenario = dataset_scenario(scenario, vtd, cfg.background_ends, role)
        self.scenario, self.vtd, self.cfg = scenario, vtd, cfg
        self.world = World(scenario, vtd)
        self.lidar = LidarSimulator(self.world, cfg.lidar, seed=cfg.lidar_seed)
        self.rt = RayTracer(self.world, RTConfig(max_depth=cfg.rt_max_depth,
                                                 samples_per_src=cfg.rt_samples_per_src, seed=cfg.rt_seed))
        self.vehicle_ids = np.array([self.world.object_index[n] for n in self.world.vehicles])

    def build(self, snapshot: int) -> dict[str, np.ndarray]:
        from somv2v.world.scatterers import scatterers_from_paths
        sc, cfg, w = self.scenario, self.cfg, self.world
        clouds = {}
        for n in sc.link_vehicles():
            s = self.lidar.scan(n, snapshot)
            clouds[n] = sensor_to_world(s.points, s.pose)
        rt_paths = self.rt.solve(snapshot)
        out = {k: [] for k in ("features", "labels", "boxes", "tx_pos", "rx_pos", "tx_vel", "rx_vel",
                               "n_valid", "link_power")}
        paths_parts, scat_parts = [], []
        for ln in sc.links:
            vt, vr = w.vehicles[ln.tx], w.vehicles[ln.rx]
            tx, rx = vt.mount_world(snapshot), vr.mount_world(snapshot)
            f = extract_features(clouds[ln.tx], clouds[ln.rx], tx, rx, cfg.features)
            lp = rt_paths[ln.name]
            scat, scat_obj = scatterers_from_paths(lp, w.object_index["ground"], cfg.scat_max_paths,
                                                   cfg.scat_dynamic_range_db, return_objects=True,
                                                   which=cfg.scat_paths)
            label, counted = scatterer_label(scat, f.box, tx, rx, cfg.features)
            cls = path_class(lp.kind, lp.obj, self.vehicle_ids, w.object_index["ground"])
            # Summed in sorted order: Sionna's path order varies with its thread scheduling,
            # and a float sum in another order differs in the last bits between runs.
            power = np.array([np.sort(lp.power[cls == c]).sum() for c in range(4)])
            keep = np.argsort(-lp.power, kind="stable")[:cfg.store_paths]
            out["features"].append(f.maps.astype(np.float16))
            out["labels"].append(label)
            out["boxes"].append(f.box.astype(np.float32))
            out["tx_pos"].append(tx)
            out["rx_pos"].append(rx)
            out["tx_vel"].append(vt.velocity_mps(snapshot, sc.rate_hz))
            out["rx_vel"].append(vr.velocity_mps(snapshot, sc.rate_hz))
            out["n_valid"].append(f.n_valid)
            out["link_power"].append(power)
            paths_parts.append((lp, keep, cls[keep]))
            scat_parts.append((scat, scat_obj))
        arr = {
            "features": np.stack(out["features"]),
            "labels": np.stack(out["labels"]).astype(np.float32),
            "boxes": np.stack(out["boxes"]).astype(np.float32),
            "n_valid": np.asarray(out["n_valid"], np.int32),
            "link_power": np.stack(out["link_power"]).astype(np.float64),
        }
        for k in ("tx_pos", "rx_pos", "tx_vel", "rx_vel"):
            arr[k] = np.stack(out[k]).astype(np.float32)
        arr["path_offsets"] = np.concatenate([[0], np.cumsum([len(k) for _, k, _ in paths_parts])]).astype(np.int64)
        arr["path_delay"] = np.concatenate([lp.delay[k] for lp, k, _ in paths_parts]).astype(np.float64)
        arr["path_gain"] = np.concatenate([lp.gain[k] for lp, k, _ in paths_parts]).astype(np.complex64)
        arr["path_doppler"] = np.concatenate([lp.doppler[k] for lp, k, _ in paths_parts]).astype(np.float32)
        depth = cfg.rt_max_depth
        arr["path_kind"] = np.concatenate([lp.kind[k].reshape(-1, depth) for lp, k, _ in paths_parts]).astype(np.uint8)
        arr["path_vertices"] = np.concatenate(
            [lp.vertices[k].reshape(-1, depth, 3) for lp, k, _ in paths_parts]).astype(np.float32)
        arr["path_object"] = np.concatenate([lp.obj[k].reshape(-1, depth) for lp, k, _ in paths_parts]).astype(np.int32)
        arr["path_class"] = np.concatenate([c for _, _, c in paths_parts]).astype(np.uint8)
        arr["scat_offsets"] = np.concatenate([[0], np.cumsum([len(s) for s, _ in scat_parts])]).astype(np.int64)
        arr["scatterers"] = np.concatenate([s.reshape(-1, 3) for s, _ in scat_parts]).astype(np.float32)
        arr["scat_object"] = np.concatenate([o for _, o in scat_parts]).astype(np.int32)
        arr["snapshot"] = np.int32(snapshot)
        arr["label_paths"] = np.str_(cfg.scat_paths)
        arr["gain_convention"] = np.str_("baseband")  # see world.raytrace.GAIN_CONVENTION
        return arr


def write_shard(path: Path, arrays: dict) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)  # atomic: a shard is either complete or absent


def _only_label_differs(old_cfg: dict, new_cfg: dict) -> bool:
    new = json.loads(json.dumps(new_cfg))
    strip = lambda c: {k: v for k, v in c.items() if k != "scat_paths"}  # noqa: E731
    return strip(old_cfg) == strip(new)


def prepare_vtd_dir(root: Path, scenario: Scenario, vtd: str, cfg: BuildConfig, role: str = "train") -> Path:
    """Create ROOT/<vtd> with its manifest, or check an existing one matches (resume)."""
    d = root / vtd
    d.mkdir(parents=True, exist_ok=True)
    scenario = dataset_scenario(scenario, vtd, cfg.background_ends, role)
    man = _manifest(scenario, vtd, cfg, World(scenario, vtd), role)
    mpath = d / "manifest.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        old.setdefault("role", "train")  # manifests before multi-scene datasets
        diff = [k for k in _SETTINGS_KEYS if old.get(k) != json.loads(json.dumps(man[k]))]
        if diff:
            hint = ""
            if diff == ["config"] and _only_label_differs(old.get("config", {}), man["config"]):
                hint = (f"; only the scatterer label differs: `somv2v dataset relabel --data {root} "
                        f"--paths {cfg.scat_paths}` converts it")
            raise DatasetError(f"{d}: was built with other settings ({', '.join(diff)} differ); "
                               f"use another --out, or delete it to rebuild{hint}")
    else:
        tmp = mpath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(man))
        os.replace(tmp, mpath)
    for stale in d.glob("*.tmp*"):
        stale.unlink()
    return d


def build_dataset(root: Path, scenario: Scenario, vtds: list[str], snapshots: list[int],
                  cfg: BuildConfig | None = None, workers: int = 2, progress: bool = True,
                  ray_address: str | None = None, role: str = "train") -> dict:
    """Build (or resume) the shards of ``snapshots`` for each VTD; returns timing and size.

    ``ray_address``: None runs a local process pool of ``workers``; "local" starts a local
    Ray, anything else joins that Ray cluster (``somv2v.world.build_ray``).
    """
    cfg = cfg or BuildConfig()
    if is_multiscene(root):   # written beside the scenes, where no reader looks (a review)
        raise DatasetError(f"{root}: holds a multi-scene dataset ({SCENES_FILE}: built with --scenarios); a "
                           f"single-scene build needs another --out")
    for s in snapshots:
        scenario.check_snapshot(s)
    t0 = time.perf_counter()
    tasks, dirs, samples = [], [], 0
    for vtd in vtds:
        scenario.vehicles_of(vtd)
        d = prepare_vtd_dir(root, scenario, vtd, cfg, role)
        dirs.append(d)
        samples += len(snapshots) * len(dataset_scenario(scenario, vtd, cfg.background_ends, role).links)
        tasks += [BuildTask(str(scenario.path), vtd, s, str(d), role) for s in snapshots
                  if not (d / shard_name(s)).exists()]
    run_tasks(tasks, cfg, len(vtds) * len(snapshots), workers, progress, ray_address)
    size = sum(f.stat().st_size for d in dirs for f in d.glob("snap_*.npz"))
    return {"wall_s": time.perf_counter() - t0, "bytes": size, "built": len(tasks), "samples": samples}


SCENES_FILE = "scenes.json"


def refuse_multi_scene(root, what: str) -> None:
    """DatasetError when ``root`` is a multi-scene dataset, for a command that reads one scene: it said "no
    ray-traced dataset" or "snapshot N is not in the dataset (it has none)" of a root whose scenes hold them (a
    review). The message names the scene folders to pass instead."""
    if not is_multiscene(root):
        return
    try:
        names = [sc["name"] for sc in read_scenes(root)]
    except (DatasetError, KeyError, TypeError):
        names = []
    listed = ", ".join(names[:6]) + (f", ... ({len(names)} in all)" if len(names) > 6 else "")
    raise DatasetError(f"{root}: a multi-scene dataset ({SCENES_FILE}); {what} reads one scene: pass --data "
                       f"{Path(root) / (names[0] if names else '<scene>')}" + (f" (its scenes: {listed})" if listed else ""))


def layout_key(sc: Scenario) -> tuple:
    """What makes a layout: the building footprints and heights (to 1 cm), whatever the file's name, comments or
    traffic. Two scenes with one key are one layout."""
    return tuple(sorted((tuple(round(v, 2) for v in b.footprint), round(b.height, 2)) for b in sc.buildings))


def scene_list(paths_by_role: dict[str, list[Path]]) -> list[dict]:
    """[{name, scenario, role, kind}] for the scenario files of each role; names must be unique, and a held-out
    (val or test) scene may not have the layout of a scene of another role: the same world under another file
    name was taken as "never trained on" (a review: only the stems were compared)."""
    out, seen, layouts = [], {}, {}
    for role, paths in paths_by_role.items():
        for p in paths:
            sc = load_scenario(p)
            name = Path(p).stem
            if name in seen:
                raise DatasetError(f"two scenarios are both named {name!r} ({seen[name]} and {p}); rename one")
            seen[name] = p
            key = layout_key(sc) if sc.buildings else None
            if key is not None:
                other = next(((n, r) for n, r in layouts.get(key, []) if r != role and "train" in (r, role)), None)
                if other is not None:
                    # (a traffic variant of a training layout is a seen layout: build it as a dataset of its own,
                    # `dataset build --scenario FILE --role test`, where evaluate does not call it held out)
                    raise DatasetError(f"{p} ({role}) has the layout of {seen[other[0]]} ({other[1]}): the same "
                                       f"buildings; a held-out scene must be a layout never trained on (a traffic "
                                       f"variant of a training layout: build it on its own with --scenario FILE "
                                       f"--role {role if role != 'train' else other[1]})")
                layouts.setdefault(key, []).append((name, role))
            out.append({"name": name, "scenario": str(p), "role": role, "kind": sc.kind,
                        "scenario_sha256": hashlib.sha256(Path(p).read_bytes()).hexdigest()})
    if not out:
        raise DatasetError("no scenarios given")
    return out


def build_scenes(root: Path, scenes: list[dict], vtds: list[str], every: int = 1,
                 cfg: BuildConfig | None = None, workers: int = 2, progress: bool = True,
                 ray_address: str | None = None) -> dict:
    """Build (or resume) a multi-scene dataset: a shard per scene, VTD and every ``every``-th
    snapshot, one ``scenes.json``.

    A rerun may add scenes (e.g. the held-out test scenes, built after a model was chosen): the
    scenes already there must all be given again, unchanged, with the same VTDs, sub-sampling
    and build settings; the new ones are appended to the scene list. Anything else (a scene
    dropped, changed or given another role, other VTDs or ``every``) is refused."""
    cfg = cfg or BuildConfig()
    if every < 1:
        raise DatasetError(f"--every must be >= 1, got {every}")
    root = Path(root)
    single = sorted(d.name for d in root.glob("*") if (d / "manifest.json").is_file()) if root.is_dir() else []
    if single and not is_multiscene(root):   # it was taken, and the single-scene data vanished (a review)
        raise DatasetError(f"{root}: holds a single-scene dataset ({', '.join(single)}: built with --scenario); "
                           f"a multi-scene build needs another --out")
    root.mkdir(parents=True, exist_ok=True)
    index = {"format_version": FORMAT_VERSION, "every": every, "vtds": list(vtds), "scenes": scenes}
    ipath = root / SCENES_FILE
    added = 0
    if ipath.exists():
        index, added = _extended_index(root, json.loads(ipath.read_text()), json.loads(json.dumps(index)))
    scenes = index["scenes"]
    t0 = time.perf_counter()
    tasks, dirs, total, samples = [], [], 0, 0
    # The scenes already there come first, so prepare_vtd_dir refuses other build settings
    # before a new scene's directory is made or the scene list is written.
    for sc_info in scenes:
        sc = load_scenario(sc_info["scenario"])
        snaps = list(range(1, sc.snapshots + 1, every))
        for vtd in vtds:
            sc.vehicles_of(vtd)
            d = prepare_vtd_dir(root / sc_info["name"], sc, vtd, cfg, sc_info["role"])
            dirs.append(d)
            total += len(snaps)
            samples += len(snaps) * len(dataset_scenario(sc, vtd, cfg.background_ends, sc_info["role"]).links)
            tasks += [BuildTask(str(sc.path), vtd, s, str(d), sc_info["role"]) for s in snaps
                      if not (d / shard_name(s)).exists()]
    if added or not ipath.exists():
        tmp = ipath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(index, indent=1))
        os.replace(tmp, ipath)
    run_tasks(tasks, cfg, total, workers, progress, ray_address)
    size = sum(f.stat().st_size for d in dirs for f in d.glob("snap_*.npz"))
    return {"wall_s": time.perf_counter() - t0, "bytes": size, "built": len(tasks), "samples": samples,
            "snapshots": total, "scenes": len(scenes), "added": added}


def _scene_key(sc: dict) -> tuple[str, str, str]:
    """A scene by name, role and content (not by the path it was given with)."""
    return sc["name"], sc["role"], sc["scenario_sha256"]


def _index_key(index: dict):
    """What must match for a resume: the scenes, the VTDs and the sub-sampling."""
    scenes = sorted(_scene_key(sc) for sc in index["scenes"])
    return index["format_version"], index["every"], sorted(index["vtds"]), scenes


def _extended_index(root: Path, old: dict, new: dict) -> tuple[dict, int]:
    """The scene list a rerun builds: ``old``'s scenes in their order, then those ``new`` adds.
    Refuses a rerun that drops or changes a scene, or changes the VTDs or ``every`` (the build
    settings are checked on each scene's manifests by ``prepare_vtd_dir``)."""
    if _index_key(old) == _index_key(new):
        return old, 0
    what = f"{root}: was built with other scenes, roles, VTDs or --every"
    if _index_key(old)[:3] != _index_key(new)[:3]:
        raise DatasetError(f"{what} (VTDs {old['vtds']}, every {old['every']}); use another --out, "
                           f"or delete it to rebuild")
    given = {_scene_key(sc): sc for sc in new["scenes"]}
    missing = [sc["name"] for sc in old["scenes"] if _scene_key(sc) not in given]
    if missing:
        raise DatasetError(f"{what}: {', '.join(missing)} {'is' if len(missing) == 1 else 'are'} there but not "
                           f"given as before (same file, same role); scenes can be added to a dataset, not "
                           f"dropped or changed: give them too, use another --out, or delete it to rebuild")
    names = {sc["name"] for sc in old["scenes"]}  # a changed scene of the same name was refused above
    kept = [given[_scene_key(sc)] for sc in old["scenes"]]  # the paths as given now
    extra = [sc for sc in new["scenes"] if sc["name"] not in names]
    return {**old, "scenes": kept + extra}, len(extra)


@dataclass(frozen=True)
class BuildTask:
    """One shard to build: a snapshot of one scenario at one VTD, written into ``out_dir``."""
    scenario: str
    vtd: str
    snapshot: int
    out_dir: str
    role: str = "train"  # a training scene's shards may hold background links (BuildConfig.background_ends)

    @property
    def group(self) -> tuple[str, str, str]:
        return (self.scenario, self.vtd, self.role)


class BuilderCache:
    """SnapshotBuilders by (scenario, VTD), the last few kept: a builder costs seconds to make
    (meshes, Embree, the Sionna scene), a shard about as much to build."""

    def __init__(self, cfg: BuildConfig, keep: int = 2):
        self.cfg, self.keep, self._b = cfg, keep, {}

    def get(self, task: BuildTask) -> SnapshotBuilder:
        key = task.group
        if key not in self._b:
            while len(self._b) >= self.keep:
                old = self._b.pop(next(iter(self._b)))
                old.rt.close()
            self._b[key] = SnapshotBuilder(load_scenario(task.scenario), task.vtd, self.cfg, task.role)
        return self._b[key]


def build_task(cache: BuilderCache, task: BuildTask) -> dict:
    return cache.get(task).build(task.snapshot)


def _pool_worker(cfg: BuildConfig, jobs, q) -> None:
    # Ctrl-C reaches the whole process group: each worker printed a KeyboardInterrupt traceback (a CLI probe,
    # 23rd session). The parent stops them (terminate) and says so in one line; the build resumes on a rerun.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # SIGTERM when the build's driver dies (kill -9, or SIGTERM before it could stop the pool): the workers went on
    # building for hours after a `timeout` or a CI stop, racing a rerun into the same --out (a scale-out review)
    die_with_parent()
    cache = BuilderCache(cfg)
    t = None
    try:
        while True:
            chunk = jobs.get()
            if chunk is None:
                return
            for t in chunk:
                write_shard(Path(t.out_dir) / shard_name(t.snapshot), build_task(cache, t))
                q.put(("done", t.snapshot))
    except BaseException as e:  # report, then let the parent stop the build
        # which shard, as the Ray path says it ("a build worker failed: RuntimeError: boom": a scale-out review)
        at = f"{Path(t.scenario).name} {t.vtd} snapshot {t.snapshot}: " if t is not None else ""
        q.put(("error", f"{at}{type(e).__name__}: {e}"))
        raise


def chunk_tasks(tasks: list[BuildTask], workers: int) -> list[list[BuildTask]]:
    """Runs of consecutive tasks of one (scenario, VTD), small enough to balance the workers
    and large enough that each builder serves many shards."""
    size = max(1, -(-len(tasks) // (workers * 4)))
    chunks: list[list[BuildTask]] = []
    for t in tasks:
        if chunks and chunks[-1][0].group == t.group and len(chunks[-1]) < size:
            chunks[-1].append(t)
        else:
            chunks.append([t])
    return chunks


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored in this process for the block (a process spawned in it inherits that), where it can be."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_tasks(tasks: list[BuildTask], cfg: BuildConfig, total: int, workers: int = 2, progress: bool = True,
              ray_address: str | None = None) -> None:
    """Build every task's shard, on a local process pool or on Ray; a tqdm bar over ``total``."""
    import multiprocessing as mp

    from tqdm import tqdm

    bar = tqdm(total=total, initial=total - len(tasks), unit="snap", desc="dataset", disable=not progress,
               smoothing=0.05)
    try:
        if not tasks:
            return
        if ray_address is not None:
            from somv2v.world.build_ray import run_tasks_on_ray
            run_tasks_on_ray(tasks, cfg, ray_address, on_done=lambda: bar.update(1), local_cpus=workers)
            return
        ctx = mp.get_context("spawn")  # Dr.Jit's threads do not survive fork
        q, jobs = ctx.Queue(), ctx.Queue()
        chunks = chunk_tasks(tasks, workers)
        for c in chunks:
            jobs.put(c)
        n = max(1, min(workers, len(chunks)))
        for _ in range(n):
            jobs.put(None)
        procs = [ctx.Process(target=_pool_worker, args=(cfg, jobs, q), daemon=True) for _ in range(n)]
        with _sigint_ignored():   # the imports of a spawned worker, before it ignores SIGINT itself
            for p in procs:
                p.start()
        remaining = len(tasks)
        try:
            while remaining:
                try:
                    kind, val = q.get(timeout=5)
                except queue.Empty:
                    if not any(p.is_alive() for p in procs):
                        codes = sorted({p.exitcode for p in procs})
                        why = ("killed by signal " + ", ".join(str(-c) for c in codes if c and c < 0)) \
                            if any(c and c < 0 for c in codes) else f"exit codes {codes}"
                        raise DatasetError(f"the build workers stopped with {remaining} snapshots left ({why}; "
                                           f"rerun the same command to resume)")
                    continue
                if kind == "error":
                    raise DatasetError(f"a build worker failed: {val}")
                remaining -= 1
                bar.update(1)
        except KeyboardInterrupt:
            bar.close()
            print(f"dataset build: interrupted with {remaining} snapshots left; rerun the same command to resume",
                  file=sys.stderr)
            raise
        finally:
            for p in procs:
                if p.is_alive() and remaining:
                    p.terminate()
                p.join()
    finally:
        bar.close()


# ----------------------------------------------------------------------------------------
# Reading


def is_multiscene(root: Path) -> bool:
    return (Path(root) / SCENES_FILE).exists()


def read_scenes(root: Path) -> list[dict]:
    """The scenes of a multi-scene root ([{name, scenario, role, kind}]); one pseudo-scene for
    a single-scene root."""
    root = Path(root)
    if not is_multiscene(root):
        return [{"name": "", "scenario": None, "role": "train", "kind": None, "root": str(root)}]
    try:
        index = json.loads((root / SCENES_FILE).read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{root / SCENES_FILE}: unreadable ({e})") from None
    return [dict(sc, root=str(root / sc["name"])) for sc in index["scenes"]]


def scene_names(root: Path, role: str) -> list[str]:
    """The names of a multi-scene root's scenes of one role (train, val or test)."""
    return [sc["name"] for sc in read_scenes(root) if sc["role"] == role]


def per_scene(root: Path, vtds: list[str], load) -> list[tuple[int, dict, dict]]:
    """``load(scene_dir)`` for every scene of a multi-scene root that has all ``vtds``, as
    (scene index, scene, result); a scene with nothing in the split (``EmptySplitError``, e.g. a
    held-out test scene asked for training samples) is left out."""
    out = []
    for i, sc in enumerate(read_scenes(root)):
        d = Path(sc["root"])
        if not all((d / v / "manifest.json").exists() for v in vtds):
            continue
        try:
            out.append((i, sc, load(d)))
        except EmptySplitError:
            continue
    return out


def read_manifest(root: Path, vtd: str) -> dict:
    """The manifest of ROOT/<vtd>; for a multi-scene root, the first scene's (all scenes share
    the build settings), with ``scenes`` listing every scene."""
    if is_multiscene(root):
        scenes = read_scenes(root)
        have = [sc for sc in scenes if (Path(sc["root"]) / vtd / "manifest.json").exists()]
        if not have:
            raise DatasetError(f"{root}: no scene has VTD {vtd!r}")
        man = read_manifest(Path(have[0]["root"]), vtd)
        man["scenes"] = scenes
        return man
    p = Path(root) / vtd / "manifest.json"
    if not p.exists():
        have = sorted(d.name for d in Path(root).iterdir() if (d / "manifest.json").is_file()) \
            if Path(root).is_dir() else []
        if have:   # another VTD's dataset: the build hint would have started a whole new build (a probe, 21st)
            raise DatasetError(f"{root}: no {vtd} VTD in this dataset (it has {', '.join(have)}); "
                               f"pass --vtd {','.join(have)}")
        raise DatasetError(f"{p.parent}: no dataset here (missing manifest.json); "
                           f"build one with `somv2v dataset build --out {root}`")
    try:
        man = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{p}: unreadable manifest ({e})") from None
    check_manifest(man, p)
    return man


# the types of the fields readers index without looking (a manifest of the wrong types was a traceback in
# `dataset info`, a probe, twentieth session); every reader takes links and split, the others are checked when
# there (review: requiring them all refused the channel tools' datasets, which need neither config nor scenario)
_MANIFEST_FIELDS = {"snapshots": int, "links": list, "split": list, "config": dict, "scenario": str, "objects": list}
_MANIFEST_REQUIRED = ("links", "split")


def check_manifest(man, path) -> None:
    """A manifest's fields have the types its readers take them to have, and ``split`` holds one split
    (-1 dropped, 0 train, 1 val, 2 test) per snapshot."""
    if not isinstance(man, dict):
        raise DatasetError(f"{path}: not a dataset manifest (a JSON {type(man).__name__}, not an object)")
    for key, kind in _MANIFEST_FIELDS.items():
        if key not in man:
            if key in _MANIFEST_REQUIRED:
                raise DatasetError(f"{path}: manifest has no {key!r}; rebuild the dataset")
            continue
        if not isinstance(man[key], kind) or (kind is int and isinstance(man[key], bool)):
            raise DatasetError(f"{path}: manifest field {key!r} is a {type(man[key]).__name__}, should be a "
                               f"{kind.__name__}; rebuild the dataset")
    split = man["split"]
    if "snapshots" in man and (len(split) != man["snapshots"] or man["snapshots"] < 1):
        raise DatasetError(f"{path}: manifest has {len(split)} split entries for {man['snapshots']} snapshots")
    if any(isinstance(s, bool) or not isinstance(s, int) or not -1 <= s <= 2 for s in split):
        bad = next(s for s in split if isinstance(s, bool) or not isinstance(s, int) or not -1 <= s <= 2)
        raise DatasetError(f"{path}: manifest split entry {bad!r} is not -1 (dropped), 0, 1 or 2")


def shard_paths(root: Path, vtd: str) -> list[Path]:
    return sorted((Path(root) / vtd).glob("snap_*.npz"))


class Shard(dict):
    """A shard's arrays by name; one it lacks is a DatasetError naming the file (a shard without ``n_valid``
    was a KeyError traceback in `dataset info`, a probe, twentieth session)."""

    def __init__(self, path, arrays):
        super().__init__(arrays)
        self.path = path

    def __missing__(self, key):
        raise DatasetError(f"{self.path}: shard has no {key!r} array (damaged, or written by another version); "
                           "delete it and rerun the build to redo it")


def load_shard(path: Path) -> dict:
    try:
        with np.load(path) as z:
            return Shard(path, {k: z[k] for k in z.files})
    except Exception as e:  # a damaged file is named, not a traceback
        raise DatasetError(f"{path}: unreadable shard ({e}); delete it and rerun the build to redo it") from None


def load_samples(root: Path, vtd: str, split: str | None = None, keys=("features", "labels", "boxes")) -> dict:
    """Stack the per-link samples of one VTD (optionally one split) into arrays.

    A multi-scene root stacks its scenes (``scene``: the index into ``read_scenes``); held-out
    scenes contribute only to their own split."""
    if is_multiscene(root):
        parts = per_scene(root, [vtd], lambda d: load_samples(d, vtd, split, keys))
        if not parts:
            raise EmptySplitError(f"{root}: no shards of VTD {vtd}{'' if split is None else ' in split ' + split}")
        for i, _, z in parts:
            z["scene"] = np.full(len(z["snapshot"]), i)
        return {k: np.concatenate([z[k] for _, _, z in parts]) for k in parts[0][2]}
    man = read_manifest(root, vtd)
    assign = np.asarray(man["split"])
    want = None if split is None else SPLITS.index(split)
    parts = {k: [] for k in keys}
    snaps = []
    for p in shard_paths(root, vtd):
        s = int(p.stem.split("_")[1])
        if want is not None and assign[s - 1] != want:
            continue
        z = load_shard(p)
        for k in keys:
            parts[k].append(z[k])
        snaps.append(np.full(len(man["links"]), s))
    if not snaps:
        raise EmptySplitError(f"{Path(root) / vtd}: no shards{'' if split is None else ' in split ' + split}")
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["snapshot"] = np.concatenate(snaps)
    out["link"] = np.tile(np.arange(len(man["links"])), len(snaps))
    return out
