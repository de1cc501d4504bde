"""`somv2v dataset build | info | show`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError, SomError
from somv2v.help_format import DefaultsOnceFormatter


def parse_snapshots(text: str, n_max: int) -> list[int]:
    """'1:1500' (inclusive), '5', or '1,2,10:20' -> sorted snapshot list."""
    out: set[int] = set()
    try:
        for part in text.split(","):
            if ":" in part:
                a, b = part.split(":")
                a, b = int(a or 1), int(b or n_max)
                if a > b:
                    raise ValueError
                out.update(range(a, b + 1))
            else:
                out.add(int(part))
    except ValueError:
        raise SomError(f"--snapshots {text!r}: expected N, A:B or a comma list of them") from None
    bad = [s for s in out if not 1 <= s <= n_max]
    if bad:
        raise SomError(f"--snapshots {text!r}: {bad[0]} is outside 1..{n_max}")
    return sorted(out)


def _vtds(text: str, scenario) -> list[str]:
    vtds = [v.strip() for v in text.split(",") if v.strip()]
    if not vtds:   # `--vtd ,` built nothing and wrote scenes.json with no VTD, refusing every later build (a review)
        raise SomError(f"--vtd {text!r}: give at least one traffic density (e.g. high,medium,low)")
    for v in vtds:
        scenario.vehicles_of(v)  # raises with the list of known VTDs
    return vtds


def scenario_files(items: list[str] | None) -> list[Path]:
    """Scenario files from a mix of files and folders (a folder: its *.yaml, sorted)."""
    out: list[Path] = []
    for it in items or []:
        p = Path(it)
        if p.is_dir():
            found = sorted(p.glob("*.yaml")) + sorted(p.glob("*.yml"))
            if not found:
                raise SomError(f"{p}: no scenario files (*.yaml) in this folder")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise SomError(f"{p}: no such scenario file or folder")
    return out


def cmd_build(args) -> int:
    from somv2v.world.dataset import BuildConfig, build_dataset, build_scenes, scene_list
    from somv2v.world.scenario import load_scenario

    if args.workers < 1:
        raise SomError(f"--workers must be >= 1, got {args.workers}")
    if args.every < 1:
        raise SomError(f"--every must be >= 1, got {args.every}")
    if args.background_ends < 0:
        raise SomError(f"--background-ends must be >= 0, got {args.background_ends}")
    cfg = BuildConfig(background_ends=args.background_ends)
    # each flag on its own: --split-guard was ignored without --split-block, and --split-block -5 was a
    # traceback (a probe, twentieth session)
    if args.split_block is not None:
        if args.split_block < 1:
            raise SomError(f"--split-block must be >= 1 snapshot, got {args.split_block}")
        cfg.split_block = args.split_block
        cfg.split_guard = max(0, args.split_block // 10)
    if args.split_guard is not None:
        cfg.split_guard = args.split_guard
    if cfg.split_guard < 0:
        raise SomError(f"--split-guard must be >= 0, got {cfg.split_guard}")
    if cfg.split_guard >= (cfg.split_block + 1) // 2:
        raise SomError(f"--split-guard {cfg.split_guard} drops every snapshot of a {cfg.split_block}-snapshot block "
                       f"(it drops that many on each side of a block edge); use less than half --split-block")
    multi = args.scenarios or args.val_scenarios or args.test_scenarios
    if multi:
        if args.scenario or args.snapshots is not None:
            raise SomError("--scenarios builds whole scenes (sub-sampled with --every); "
                           "--scenario and --snapshots are for a single-scene build")
        scenes = scene_list({"train": scenario_files(args.scenarios), "val": scenario_files(args.val_scenarios),
                             "test": scenario_files(args.test_scenarios)})
        vtds = [v.strip() for v in args.vtd.split(",") if v.strip()]
        for sc_info in scenes:
            _vtds(args.vtd, load_scenario(sc_info["scenario"]))
        r = build_scenes(Path(args.out), scenes, vtds, args.every, cfg, workers=args.workers,
                         progress=not args.quiet, ray_address=args.ray)
        roles = {k: sum(s["role"] == k for s in scenes) for k in ("train", "val", "test")}
        added = f", {r['added']} of them added to the dataset," if r["added"] else ""
        print(f"dataset: {r['samples']} samples from {r['scenes']} scenes{added} ({roles['train']} train, "
              f"{roles['val']} val, {roles['test']} test held out) x {len(vtds)} VTD, {r['snapshots']} snapshots "
              f"(every {args.every}th); {r['built']} built in {r['wall_s']:.1f} s, {r['bytes'] / 2**20:.1f} MiB in {args.out}")
        return 0
    sc = load_scenario(args.scenario)
    vtds = _vtds(args.vtd, sc)
    # an empty --snapshots "" meant all 1500 snapshots (a CLI probe, 23rd session): only a missing one does
    text = f"1:{sc.snapshots}" if args.snapshots is None else args.snapshots
    snaps = parse_snapshots(text, sc.snapshots)[::args.every]
    r = build_dataset(Path(args.out), sc, vtds, snaps, cfg, workers=args.workers, progress=not args.quiet,
                      ray_address=args.ray, role=args.role)
    print(f"dataset: {r['samples']} samples ({len(vtds)} VTD x {len(snaps)} snapshots, {len(sc.links)} links "
          f"{'+ background links ' if cfg.background_ends and args.role == 'train' else ''}each), "
          f"{r['built']} snapshots built in {r['wall_s']:.1f} s, {r['bytes'] / 2**20:.1f} MiB in {args.out}")
    return 0


def dataset_stats(root: Path, vtd: str) -> dict:
    from somv2v.world.dataset import load_shard, read_manifest, shard_paths
    from somv2v.world.split import SPLITS

    man = read_manifest(root, vtd)
    files = shard_paths(root, vtd)
    if not files:
        raise DatasetError(f"{Path(root) / vtd}: manifest but no shards yet")
    assign = np.asarray(man["split"])
    n_links = len(man["links"])
    per_split = {s: 0 for s in SPLITS}
    dropped = 0
    zero_cells = cells = 0
    scat, valid, paths, power = [], [], [], []
    for p in files:
        s = int(p.stem.split("_")[1])
        a = assign[s - 1]
        if a < 0:
            dropped += n_links
        else:
            per_split[SPLITS[a]] += n_links
        z = load_shard(p)
        lab = z["labels"]
        zero_cells += int((lab == 0).sum())
        cells += lab.size
        scat.append(np.diff(z["scat_offsets"]))
        valid.append(z["n_valid"])
        paths.append(np.diff(z["path_offsets"]))
        power.append(z["link_power"])
    scat, valid, paths = (np.concatenate(x) for x in (scat, valid, paths))
    power = np.concatenate(power)
    frac = power / np.maximum(power.sum(1, keepdims=True), 1e-300)
    size = sum(p.stat().st_size for p in files)
    return {"vtd": vtd, "snapshots": len(files), "samples": len(files) * n_links, "split": per_split,
            "guard_dropped": dropped, "label_zero_fraction": zero_cells / max(cells, 1),
            "scatterers_per_link": {"mean": float(scat.mean()), "median": float(np.median(scat)),
                                    "p90": float(np.percentile(scat, 90))},
            "valid_points_per_link": {"mean": float(valid.mean()), "median": float(np.median(valid)),
                                      "p90": float(np.percentile(valid, 90))},
            "stored_paths_per_link": float(paths.mean()),
            "power_fraction": {k: float(frac[:, i].mean()) for i, k in enumerate(("los", "ground", "static", "dynamic"))},
            "bytes": size}


def _found_vtds(root: Path, text: str | None) -> list[str]:
    """The VTDs named in ``--vtd``, or every VTD directory of ``root`` that has a manifest."""
    vtds = [v for v in text.split(",") if v] if text else sorted(
        p.name for p in root.iterdir() if (p / "manifest.json").exists()) if root.is_dir() else []
    if not vtds:
        raise DatasetError(f"{root}: no dataset here; build one with `somv2v dataset build --out {root}`")
    return vtds


def cmd_info(args) -> int:
    import json

    from somv2v.world.dataset import is_multiscene, read_scenes

    root = Path(args.data)
    if is_multiscene(root):
        rows = []
        for sc in read_scenes(root):
            d = Path(sc["root"])
            for v in _found_vtds(d, args.vtd):
                r = dataset_stats(d, v)
                r.update(scene=sc["name"], role=sc["role"], kind=sc["kind"])
                rows.append(r)
    else:
        rows = [dataset_stats(root, v) for v in _found_vtds(root, args.vtd)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    if rows and "scene" in rows[0]:
        tot = {k: sum(r["split"][k] for r in rows) for k in ("train", "val", "test")}
        print(f"{len({r['scene'] for r in rows})} scenes: {sum(r['samples'] for r in rows)} samples, "
              f"train/val/test {tot['train']}/{tot['val']}/{tot['test']}, {sum(r['bytes'] for r in rows) / 2**20:.1f} MiB")
    for r in rows:
        sp = r["split"]
        if "scene" in r:
            print(f"scene {r['scene']} ({r['kind']}, {r['role']}{' scene held out' if r['role'] != 'train' else ''}):")
        print(f"[{r['vtd']}] {r['samples']} samples from {r['snapshots']} snapshots, {r['bytes'] / 2**20:.1f} MiB")
        print(f"  split train/val/test: {sp['train']}/{sp['val']}/{sp['test']} (guard dropped {r['guard_dropped']})")
        print(f"  label cells that are zero: {100 * r['label_zero_fraction']:.1f} %")
        s, v = r["scatterers_per_link"], r["valid_points_per_link"]
        print(f"  scatterers per link: mean {s['mean']:.1f}, median {s['median']:.0f}, p90 {s['p90']:.0f}")
        print(f"  valid LiDAR points per link: mean {v['mean']:.0f}, median {v['median']:.0f}, p90 {v['p90']:.0f}")
        pf = r["power_fraction"]
        print(f"  ray-traced power (mean share): LoS {100 * pf['los']:.1f} %, ground {100 * pf['ground']:.1f} %, "
              f"static {100 * pf['static']:.1f} %, dynamic {100 * pf['dynamic']:.1f} %")
        print(f"  stored paths per link: {r['stored_paths_per_link']:.0f}")
    return 0


def cmd_relabel(args) -> int:
    from somv2v.world.relabel import relabel_dataset

    root = Path(args.data)
    vtds = _found_vtds(root, args.vtd)
    if args.workers < 1:
        raise SomError(f"--workers must be >= 1, got {args.workers}")
    r = relabel_dataset(root, vtds, args.paths, workers=args.workers, progress=not args.quiet)
    print(f"dataset relabel: {r['rewritten']} shards rewritten, {r['skipped']} already '{args.paths}', "
          f"{r['possibly_incomplete_links']} links with all stored paths inside the range (a weaker specular path could be missing; see somv2v.world.relabel)")
    return 0


def cmd_show(args) -> int:
    from somv2v.world.show import figure_path, show_link

    out = show_link(Path(args.data), args.vtd, args.snapshot, args.link, figure_path(args.out), scenario=args.scenario)
    print(f"dataset show: wrote {out}")
    return 0


def register(sub, name="dataset"):
    p = sub.add_parser(name, help="build / info / show of the ScaR dataset")
    dsub = p.add_subparsers(dest="dataset_command", metavar="{build,info,relabel,show}", required=True)

    b = dsub.add_parser("build", help="build (or resume) the dataset: LiDAR + ray tracing + features",
                        formatter_class=DefaultsOnceFormatter)
    b.add_argument("--scenario", default=None, help="scenario YAML of a single-scene build (default: the shipped crossroad)")
    b.add_argument("--scenarios", nargs="+", default=None, metavar="FILE_OR_DIR",
                   help="multi-scene build: training scenes (block split into train/val/test)")
    b.add_argument("--val-scenarios", nargs="+", default=None, metavar="FILE_OR_DIR",
                   help="held-out validation scenes (every snapshot in val; never trained on)")
    b.add_argument("--test-scenarios", nargs="+", default=None, metavar="FILE_OR_DIR",
                   help="held-out test scenes (every snapshot in test; never trained or selected on). "
                        "A rerun into an existing --out may add scenes: give the ones there again too")
    b.add_argument("--every", type=int, default=1, help="keep every k-th snapshot (sub-sampling)")
    b.add_argument("--background-ends", type=int, default=0, metavar="K",
                   help="K background vehicles per VTD (the closest to the link vehicles) as extra link ends "
                        "in the training scenes, linked to every link vehicle; held-out scenes keep their links "
                        "(somv2v/world/background_links.py)")
    b.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="build on Ray: a local Ray, or join the cluster at ADDRESS (the `ray` extra)")
    b.add_argument("--vtd", default="high,medium,low", help="comma-separated traffic densities")
    b.add_argument("--snapshots", default=None, help="range A:B (inclusive), N, or a comma list (default: all)")

    b.add_argument("--out", default="data", help="dataset directory")
    b.add_argument("--workers", type=int, default=2, help="worker processes (with --ray local: the CPUs the local "
                   "Ray gets)")
    b.add_argument("--split-block", type=int, default=None,
                   help="snapshots per split block (default 50; small builds need small blocks)")
    b.add_argument("--split-guard", type=int, default=None, help="snapshots dropped on each side of a block edge (default: a tenth of --split-block, 5 for the default "
                        "block)")
    b.add_argument("--role", default="train", choices=("train", "val", "test"),
                   help="single-scene build: train = block split into train/val/test; val/test = the scene is "
                        "held out whole (every snapshot in that split, e.g. a few windows of a held-out world)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_build, sigterm_interrupts=True)   # SIGTERM stops the pool as Ctrl-C does

    i = dsub.add_parser("info", help="samples, label sparsity, scatterers and points per link")
    i.add_argument("--data", default="data")
    i.add_argument("--vtd", default=None, help="comma-separated (default: all found)")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)

    r = dsub.add_parser("relabel", help="recompute scatterers and labels from the stored paths (no ray tracing)",
                        formatter_class=DefaultsOnceFormatter)
    r.add_argument("--data", default="data", help="dataset directory")
    r.add_argument("--vtd", default=None, help="comma-separated (default: all found)")
    r.add_argument("--paths", default="specular", help="scatterer definition: specular or all")
    r.add_argument("--workers", type=int, default=2, help="worker processes")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_relabel)

    s = dsub.add_parser("show", help="top-down PNG of one snapshot and link (like the paper's Fig. 3c)")
    s.add_argument("--data", default="data")
    s.add_argument("--vtd", default="low")
    s.add_argument("--snapshot", type=int, default=800)
    s.add_argument("--link", default="Car1-Car3")
    s.add_argument("--scenario", default=None, help="scenario YAML (default: the one in the manifest)")
    s.add_argument("--out", default="dataset_show.png")
    s.set_defaults(func=cmd_show)
