"""`somv2v scenario generate | show | validate`: procedural worlds in the scenario-file format."""

from __future__ import annotations

from pathlib import Path

from somv2v.errors import SomError
from somv2v.help_format import DefaultsOnceFormatter


def cmd_generate(args) -> int:
    from somv2v.world.generate import generate_scenario, link_distance_range, write_scenario

    if args.count < 1:
        raise SomError(f"--count must be >= 1, got {args.count}")
    if args.count > 1 and Path(args.out).suffix in (".yaml", ".yml"):  # it made a folder named s6.yaml
        raise SomError(f"--out {args.out}: --count {args.count} writes several files; give a folder")
    # --out is FILE.yaml or a folder; `--out g.txt` made a folder g.txt/ and wrote in it, and an existing file
    # was replaced without a word (somv2v/data/crossroad.yaml, the default scenario, among them): a CLI probe,
    # 23rd session. A name with another suffix is refused unless it is a folder already; a file that exists is
    # replaced only with --force, as `bag sim` does.
    base = Path(args.out)
    if base.suffix not in ("", ".yaml", ".yml") and not base.is_dir():
        raise SomError(f"--out {args.out}: give FILE.yaml (or .yml), or a folder (a name without a suffix)")
    seeds = [args.seed + i for i in range(args.count)]
    if args.count == 1 and base.suffix in (".yaml", ".yml"):
        paths = [base]
    else:
        paths = [base / f"{args.kind}_s{seed}.yaml" for seed in seeds]
    for out in paths:   # all of them, before the first is written
        if out.is_file() and not args.force:
            raise SomError(f"--out {out}: exists; pass --force to replace it, or give another name")
    outs = []
    for seed, out in zip(seeds, paths):
        raw = generate_scenario(seed, args.kind)
        write_scenario(raw, out)
        lo, hi = link_distance_range(raw)
        outs.append(out)
        print(f"scenario generate: wrote {out} ({args.kind}, seed {seed}: {len(raw['buildings'])} buildings, "
              f"{len(raw['trees']['positions'])} trees, {len(raw['vehicles'])} vehicles, links {lo:.0f}-{hi:.0f} m)")
    return 0


def cmd_show(args) -> int:
    from somv2v.world.scenario import load_scenario
    from somv2v.world.scenario_show import show_scenario

    from somv2v.world.show import figure_path
    sc = load_scenario(args.file)
    out = figure_path(args.out) if args.out else Path(args.file).with_suffix(".png")
    show_scenario(sc, out, args.vtd, args.snapshot)
    print(f"scenario show: wrote {out}")
    return 0


def cmd_validate(args) -> int:
    from somv2v.world.scenario import load_scenario
    from somv2v.world.validate import check_scenario

    for f in args.files:
        sc = load_scenario(f)
        check_scenario(sc)
        print(f"scenario validate: {f}: ok ({sc.kind}, {len(sc.vehicles)} vehicles, {sc.snapshots} snapshots, "
              f"no overlaps{', vehicles on lanes' if sc.streets else ''})")
    return 0


def register(sub, name="scenario"):
    from somv2v.world.generate import KINDS

    p = sub.add_parser(name, help="generate / show / validate scenario files")
    ssub = p.add_subparsers(dest="scenario_command", metavar="{generate,show,validate}", required=True)
    g = ssub.add_parser("generate", help="write a random urban scenario (deterministic per seed)",
                        formatter_class=DefaultsOnceFormatter)
    g.add_argument("--seed", type=int, default=0, help="random seed (the first one, with --count)")
    g.add_argument("--kind", default="crossroad", choices=KINDS, help="street layout")
    g.add_argument("--count", type=int, default=1, help="how many scenarios (seeds seed..seed+count-1)")
    g.add_argument("--out", required=True,
                   help="FILE.yaml, or a folder (always with --count > 1) that gets KIND_sSEED.yaml files")
    g.add_argument("-f", "--force", action="store_true", help="replace existing scenario files")
    g.set_defaults(func=cmd_generate)
    s = ssub.add_parser("show", help="top-down PNG of a scenario", formatter_class=DefaultsOnceFormatter)
    s.add_argument("file", help="scenario YAML")
    s.add_argument("--vtd", default="high", help="traffic density to draw")
    s.add_argument("--snapshot", type=int, default=1, help="snapshot whose vehicle positions are drawn")
    s.add_argument("--out", default=None, help="PNG path (default: next to the file)")
    s.set_defaults(func=cmd_show)
    v = ssub.add_parser("validate", help="check scenario files: format, no overlaps, vehicles on lanes")
    v.add_argument("files", nargs="+")
    v.set_defaults(func=cmd_validate)
