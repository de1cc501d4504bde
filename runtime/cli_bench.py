"""`somv2v bench`: per-stage and end-to-end latency for 1, 6, 18 and 72 links (see runtime/bench.py)."""


def register(sub, name="bench"):
    p = sub.add_parser(name, help="latency benchmark of the pipeline for 1, 6, 18 and 72 links",
                       description="Replays a LiDAR bag at 1x through scar and channel nodes (separate processes, "
                                   "sharded by workers) and prints latency percentiles per stage, CPU per frame and "
                                   "each stage's arithmetic floor. 1-18 links run on the crossroad, 72 on "
                                   "crossroad_72 (nine link vehicles).")
    p.add_argument("--links", type=int, nargs="+", default=[1, 6, 18], help="link counts: 1..18 or 72")
    p.add_argument("--seconds", type=float, default=5.0, help="bag length to replay")
    p.add_argument("--bag", default=None, help="LiDAR bag of the crossroad (default: bags/bench_crossroad.mcap, "
                                               "simulated if absent)")
    p.add_argument("--model", default=None, help="ONNX model (default: the shipped one)")
    p.add_argument("--scar-workers", type=int, default=None, help="scar processes (default 1; 2 for 72 links)")
    p.add_argument("--channel-workers", "--channel-procs", dest="channel_workers", type=int, default=None,
                   help="channel processes (default 2)")
    p.add_argument("--repeats", type=int, default=1, help="runs per link count; figures are their medians")
    p.add_argument("--scar", nargs="+", default=[], metavar="key:=value",
                   help="scar node parameters for every run (e.g. infer_split:=false feature_threads:=1)")
    p.add_argument("--no-floors", action="store_true", help="do not measure the machine or print the floors")
    p.add_argument("--json", default=None, help="also write the results here")
    p.set_defaults(func=_bench)


def _bench(args):
    from somv2v.errors import SomError
    from .bench import run_bench
    bad = [n for n in args.links if not (1 <= n <= 18 or n == 72)]
    if bad:
        raise SomError(f"--links {bad}: each must be 1..18 or 72")
    if not 0.1 <= args.seconds <= 3600:   # below a frame it ran the graph, then divided by 0 frames (a review)
        raise SomError(f"--seconds {args.seconds}: must be at least one frame (0.1 s) and at most 3600")
    for flag, v in (("--scar-workers", args.scar_workers), ("--channel-workers", args.channel_workers),
                    ("--repeats", args.repeats)):
        if v is not None and v < 1:
            raise SomError(f"{flag} {v}: must be >= 1")
    if args.json:
        from somv2v.outputs import check_output_file
        check_output_file(args.json, "--json")
    from .bench import plan
    rows = [plan(n) for n in args.links]
    # more workers than a row can use were quietly fewer (a probe, twentieth session: --scar-workers 99 ran 3)
    most_pairs = max(len({tuple(sorted(l.split("-", 1))) for l in links}) for _, links, _, _ in rows)
    most_links = max(len(links) for _, links, _, _ in rows)
    if args.scar_workers is not None and args.scar_workers > most_pairs:
        raise SomError(f"--scar-workers {args.scar_workers}: more than the {most_pairs} link pairs to share "
                       f"(scar serves both directions of a pair)")
    if args.channel_workers is not None and args.channel_workers > most_links:
        raise SomError(f"--channel-workers {args.channel_workers}: more than the {most_links} links to share")
    from .params import ParamError, parse_assignments
    scar_params, remaps, _ = parse_assignments(args.scar, "--scar")
    if remaps:
        raise ParamError(f"--scar: {sorted(remaps)}: topic remaps are not scar parameters")
    res = run_bench(args.links, args.seconds, args.bag, args.model, args.channel_workers,
                    scar_workers=args.scar_workers, repeats=args.repeats, floors=not args.no_floors,
                    scar_params=scar_params)
    if args.json:
        from pathlib import Path

        from somv2v.outputs import strict_json
        # its folder made (checked before the run: the results were lost after it), and strict JSON: a stage
        # without samples was the bare token NaN, which jq and JSON.parse refuse (a measurement review)
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(strict_json(res))
    return 0
