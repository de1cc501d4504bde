"""`somv2v bench`: per-stage and end-to-end latency for 1, 6 and 18 links (see runtime/bench.py)."""


def register(sub, name="bench"):
    p = sub.add_parser(name, help="latency benchmark of the pipeline for 1, 6 and 18 links",
                       description="Replays a LiDAR bag at 1x through scar and channel nodes (separate processes) "
                                   "and prints latency percentiles per stage.")
    p.add_argument("--links", type=int, nargs="+", default=[1, 6, 18])
    p.add_argument("--seconds", type=float, default=5.0, help="bag length to replay")
    p.add_argument("--bag", default=None, help="LiDAR bag (default: bags/bench_crossroad.mcap, simulated if absent)")
    p.add_argument("--model", default=None, help="ONNX model (default: the shipped one)")
    p.add_argument("--channel-procs", type=int, default=2, help="channel node processes")
    p.set_defaults(func=_bench)


def _bench(args):
    from .bench import run_bench
    bad = [n for n in args.links if not 1 <= n <= 18]
    if bad:
        from somv2v.errors import SomError
        raise SomError(f"--links {bad}: each must be 1..18")
    run_bench(args.links, args.seconds, args.bag, args.model, args.channel_procs)
    return 0
