"""`somv2v bag record | play | info | recover | sim | import | export`."""
from __future__ import annotations

import math
import sys


def register(sub, name="bag"):
    p = sub.add_parser(name, help="record / play / info / recover / import / export of MCAP bags")
    bsub = p.add_subparsers(dest="bag_cmd", metavar="record|play|info|recover|sim|import|export", required=True)
    r = bsub.add_parser("record", help="record topics to an MCAP file (Ctrl-C to stop)")
    r.add_argument("topics", nargs="*", help="topics (default: all)")
    r.add_argument("-o", "--output", default=None, help="file (default bags/<time>.mcap)")
    r.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    r.set_defaults(func=_record)
    pl = bsub.add_parser("play", help="publish a bag's messages with their original timing")
    pl.add_argument("bag")
    pl.add_argument("-r", "--rate", type=float, default=1.0, help="speed factor (0 = as fast as possible: waits for subscribers, delivers every message; scar "
                    "keeps each vehicle's newest scan and refuses one more than its max_ahead_s (1 s) past the "
                    "last frame it had time for: give scar and channel max_ahead_s:=30 to follow such a replay)")
    pl.add_argument("-l", "--loop", action="store_true")
    pl.add_argument("-s", "--start", type=float, default=0.0, help="start S seconds into the bag")
    pl.add_argument("-d", "--duration", type=float, default=0.0,
                    help="play D seconds of the bag from the start (0: to the end; with --loop, that span repeats)")
    pl.add_argument("--topics", nargs="*", default=[])
    pl.add_argument("--wait-subscribers", action="store_true", help="start once every topic has a subscriber")
    pl.set_defaults(func=_play)
    i = bsub.add_parser("info", help="topics, types, counts and duration of a bag")
    i.add_argument("bag")
    i.set_defaults(func=_info)
    rc = bsub.add_parser("recover", help="get the complete messages of a damaged bag (a killed recording) back")
    rc.add_argument("bag")
    rc.add_argument("-o", "--output", default=None, help="file (default <bag>.recovered.mcap)")
    rc.add_argument("-f", "--force", action="store_true", help="replace an existing output file")
    rc.set_defaults(func=_recover, sigterm_interrupts=True)
    s = bsub.add_parser("sim", help="write a bag of simulated LiDAR scans (no bus needed)")
    s.add_argument("output")
    s.add_argument("--seconds", type=float, default=12.0)
    s.add_argument("--vtd", default="high")
    s.add_argument("--scenario", default=None)
    s.add_argument("--vehicles", nargs="*", default=None, help="default: the link vehicles")
    s.add_argument("--first-snapshot", type=int, default=1)
    s.add_argument("-f", "--force", action="store_true", help="replace an existing output file")
    s.set_defaults(func=_sim, sigterm_interrupts=True)
    from .cli_bag_io import register as register_io  # import / export (issue 12)
    register_io(bsub)


def cli_node_name(kind: str) -> str:
    """A name no other CLI process uses: two `bag play` must not look like one node to the master."""
    import os
    return f"{kind}_{os.getpid()}"


def _record(args):
    from .runner import run
    params = {"topics": args.topics, "compression": args.compression}
    if args.output:
        params["output"] = args.output
    return run("recorder", params, {}, cli_node_name("recorder"))


def _play(args):
    from .runner import run
    return run("replay", {"bag": args.bag, "rate": args.rate, "loop": args.loop, "start": args.start,
                          "duration": args.duration, "topics": args.topics, "wait_subscribers": args.wait_subscribers}, {},
               cli_node_name("replay"))


def _info(args):
    from .bag import bag_info
    info = bag_info(args.bag)
    print(f"path:      {info['path']}")
    print(f"size:      {info['bytes'] / 1e6:.1f} MB")
    print(f"messages:  {info['messages']}")
    print(f"duration:  {info['duration_s']:.2f} s")
    print(f"start/end: {info['start_ns']} / {info['end_ns']} ns")
    print("topics:")
    w = max((len(t) for t in info["topics"]), default=5)
    for t, r in info["topics"].items():
        print(f"  {t:<{w}}  {r['count']:>6} msgs  {r['type']} ({r['encoding']})")
    return 0


def _recover(args):
    from pathlib import Path

    from .bag import recover_bag
    from .cli_bag_io import refuse_existing
    out = args.output or str(Path(args.bag).with_suffix("")) + ".recovered.mcap"
    refuse_existing(out, args.force, "-o")
    try:
        r = recover_bag(args.bag, out)
    except KeyboardInterrupt:   # the output goes under its name only when complete (recover_bag)
        print(f"\nrecover: interrupted; {out} not written", file=sys.stderr)
        return 130
    skipped = f"; {r['bad_chunks']} damaged chunk(s) skipped" if r.get("bad_chunks") else ""
    print(f"recovered {r['messages']} messages on {len(r['topics'])} topics into {r['output']} "
          f"(read up to: {r['stopped']}{skipped})")
    return 0


def _sim(args):
    from nodes.lidar_sim import bag_span, simulate_to_bag
    from somv2v.errors import SomError

    from .cli_bag_io import refuse_existing
    refuse_existing(args.output, args.force, "OUTPUT")
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise SomError(f"sim: --seconds {args.seconds}: must be a finite number > 0")
    # --seconds 0.05 wrote 0 scans with rc 0, and 1e12 was cut at the scenario's end without a word (a CLI
    # probe, 23rd session): simulate_to_bag's own count of frames (bag_span), checked and reported here
    from somv2v.world.scenario import load_scenario
    sc = load_scenario(args.scenario)
    frames, last = bag_span(sc, args.seconds, args.first_snapshot)
    if frames < 1:
        raise SomError(f"sim: --seconds {args.seconds}: shorter than one frame (the frame period is "
                       f"{1 / sc.rate_hz:g} s, {sc.rate_hz:g} Hz)")
    sc.check_snapshot(args.first_snapshot)
    cut = ""
    if args.first_snapshot + frames - 1 > last:
        cut = (f" (--seconds {args.seconds:g} cut at the scenario's end: snapshots {args.first_snapshot}.."
               f"{last}, {(last - args.first_snapshot + 1) / sc.rate_hz:g} s)")
    try:
        n = simulate_to_bag(args.output, seconds=args.seconds, vtd=args.vtd, scenario=args.scenario,
                            vehicles=args.vehicles, first_snapshot=args.first_snapshot, progress=True)
    except KeyboardInterrupt:   # the bag goes under its name only when complete: say that nothing was written
        print(f"\nsim: interrupted; {args.output} not written", file=sys.stderr)
        return 130
    print(f"wrote {n} scans to {args.output}{cut}")
    return 0
