"""`somv2v bag import | export`: the doors to the ROS / KITTI / Foxglove world (the `io` and `view` extras)."""
from __future__ import annotations

import sys


def register(bsub):
    im = bsub.add_parser("import", help="logged LiDAR (ROS 1/2 bag, KITTI, PCD/PLY folder, Velodyne PCAP) -> a somv2v bag")
    im.add_argument("inputs", nargs="+", metavar="INPUT",
                    help="a ROS bag (with --map), or per-vehicle sources PATH[=Vehicle]: a KITTI raw or odometry "
                         "sequence, a point-cloud folder with a pose file, a .pcap")
    im.add_argument("-o", "--output", required=True, help="the somv2v bag to write (.mcap)")
    im.add_argument("--format", default="auto", help="auto | ros | kitti-raw | kitti-odometry | folder | pcap")
    im.add_argument("--map", dest="topic_map", default=None, help="ROS: /car1/points=Car1,/car2/points=Car2")
    im.add_argument("--odom", dest="odom_map", default=None,
                    help="ROS: nav_msgs/Odometry poses, /car1/odom=Car1,... (default: poses from /tf)")
    im.add_argument("--world-frame", default=None, help="ROS /tf: the world frame (default: the root of the tf tree)")
    im.add_argument("--mount", default=None, help="static body -> sensor offset: x,y,z[,yaw] or x,y,z,roll,pitch,yaw")
    im.add_argument("--poses", default=None, help="pose file of a folder / PCAP / KITTI odometry sequence")
    im.add_argument("--pose", dest="fixed_pose", default=None, help="PCAP of a parked sensor: X,Y,Z,YAW")
    im.add_argument("--frame", default="rep103", choices=["rep103", "ned"],
                    help="folder: ned = AirSim / SynthSoM (NED world, FRD sensor, 20 Hz), converted to REP 103")
    im.add_argument("--rate-in", dest="rate_in_hz", type=float, default=None,
                    help="folder without a time column: its sweep rate (default 10 Hz; 20 with --frame ned)")
    im.add_argument("--velodyne-model", default="VLP16")
    im.add_argument("--rate", dest="rate_hz", type=float, default=10.0, help="the output frame clock (Hz)")
    im.add_argument("--max-skew-ms", type=float, default=25.0,
                    help="a vehicle's sweep may be this far from a frame tick (else the frame is left out)")
    im.add_argument("--origin", default="none", help="world origin: none, first (under the first pose) or X,Y,Z")
    im.add_argument("--sensor-height", dest="sensor_height_m", type=float, default=1.75,
                    help="with --origin first: the first sensor's height above the ground plane z = 0")
    # LiDAR floats hardly compress: on simulated 16-channel scans zstd saved 10 % of the size for a third of
    # the import's CPU, lz4 saved nothing
    im.add_argument("--compression", default="none", choices=["zstd", "lz4", "none"],
                    help="of the output bag (default none: zstd makes it ~10%% smaller and the import ~1.5x slower)")
    im.add_argument("-f", "--force", action="store_true", help="replace an existing output bag")
    im.set_defaults(func=_import, sigterm_interrupts=True)
    register_export(bsub)


def _import(args):
    from .bag_import import ImportOptions, import_log
    refuse_existing(args.output, args.force, "-o")
    opt = ImportOptions(**{k: getattr(args, k) for k in ImportOptions.__dataclass_fields__})
    r = import_log(args.inputs, args.output, opt)
    unused = sum(r["unused_sweeps"].values())
    print(f"wrote {r['scans']} scans ({r['frames']} frames x {', '.join(r['vehicles'])}; {r['dropped_ticks']} ticks "
          f"left out, where a vehicle had no sweep within {opt.max_skew_ms:g} ms; {unused} input sweeps on no frame tick) to {args.output} in "
          f"{r['total_s']:.2f} s ({r['log_seconds'] / max(r['total_s'], 1e-9):.0f}x real time)")
    for v, n in sorted(r["crowded_ticks"].items()):
        # two runs of one sensor's stamps interleaved: each tick took one of them, so the bag mixes the two
        print(f"warning: {v}: {n} frame ticks had two or more of its sweeps within {opt.max_skew_ms:g} ms, one kept "
              f"each ({r['unused_sweeps'].get(v, 0)} of its sweeps left out): its stamps overlap, as after a sensor or "
              f"driver restart that began its clock again (import the parts before and after it separately), or "
              f"a driver stamped some sweeps twice, a few ms apart",
              file=sys.stderr)
    if r["empty_scans"]:
        print(f"warning: {r['empty_scans']} of the {r['scans']} scans have no finite point (a dead or covered "
              "sensor, or a cloud of NaNs); scar sees nothing around that vehicle then", file=sys.stderr)
    known = shipped_vehicles()
    unknown = [v for v in r["vehicles"] if v not in known]
    if unknown:   # `car1` was taken without a word, and then paired with no link (a client probe, 21st session)
        print(f"warning: {', '.join(unknown)}: in no shipped scenario (their vehicles: {', '.join(known)}"
              f"; names are case-sensitive): these scans reach a link only with a scenario of your own that names "
              f"them", file=sys.stderr)
    return 0


def shipped_vehicles() -> list[str]:
    """Every vehicle name of the shipped scenarios (somv2v/data/*.yaml), in natural order."""
    from pathlib import Path

    from somv2v.io.sequence import natural_key
    from somv2v.world.scenario import load_scenario
    names: set = set()
    for f in (Path(__file__).resolve().parent.parent / "somv2v" / "data").glob("*.yaml"):
        sc = load_scenario(f)
        names |= {str(v) for vtd in sc.vtd for v in sc.vtd[vtd]}
    return sorted(names, key=natural_key)


def register_export(bsub):
    ex = bsub.add_parser("export", help="a somv2v bag -> a Foxglove MCAP (--foxglove) or a ROS 2 bag (--ros2)")
    ex.add_argument("bag")
    g = ex.add_mutually_exclusive_group(required=True)
    g.add_argument("--foxglove", metavar="OUT.mcap", help="MCAP in Foxglove's well-known schemas (protobuf) + JSON summaries")
    g.add_argument("--ros2", metavar="OUT_DIR", help="a ROS 2 bag: PointCloud2, Odometry, /tf, somv2v_msgs ChannelState / ScattererMap")
    ex.add_argument("--storage", default=None, choices=["mcap", "sqlite3"], help="--ros2 storage plugin (default mcap)")
    ex.add_argument("--max-points", type=int, default=0, help="--foxglove: at most this many points per cloud (0 = all)")
    ex.add_argument("-f", "--force", action="store_true", help="--foxglove: replace an existing OUT.mcap")
    ex.set_defaults(func=_export, sigterm_interrupts=True)


def refuse_existing(out, force: bool, flag: str) -> None:
    """An output file that exists is replaced only with --force: `bag export --foxglove` replaced a somv2v bag
    given by mistake as OUT, silently (a bag probe, 21st session; --ros2 already refused an existing folder), and
    `bag sim` / `bag import` replaced an earlier bag the same way (22nd session). ROS 2's `bag record -o` refuses
    an existing output too. One that could not be written (somv2v.outputs' rule) is refused here too, before the
    work: `bag sim` under a path part that is a file simulated first, then failed on a bare "File exists"."""
    from pathlib import Path

    from .bag import BagError, check_output_file
    if not out:
        return
    if Path(out).is_file() and not force:
        raise BagError(f"{flag} {out}: exists; pass --force to replace it, or give another name")
    check_output_file(out, flag)   # a directory, a device, a folder part that is a file: before any work


def _export(args):
    from .bag import BagError, refuse_same_file
    from .bag_export import LeftOut, export_foxglove, export_ros2
    for flag, out in (("--foxglove", args.foxglove), ("--ros2", args.ros2)):
        if out is not None and not out.strip():   # '' is falsy: it was taken for "no --foxglove" (a view review)
            raise BagError(f"export: {flag} needs an output name")
    refuse_same_file(args.foxglove or args.ros2, args.bag, "export")
    if args.foxglove and args.storage:   # taken and ignored (a CLI probe, 23rd session), as the two below were
        raise BagError(f"export: --storage {args.storage} is for --ros2; --foxglove writes MCAP")
    if args.ros2 and args.max_points:
        raise BagError(f"export: --max-points {args.max_points} is for --foxglove; --ros2 keeps every point")
    if args.ros2 and args.force:
        raise BagError("export: --force is for --foxglove; --ros2 does not replace an existing folder")
    if args.max_points < 0:
        raise BagError(f"export: --max-points {args.max_points}: give 0 (every point) or a positive count")
    left_out = LeftOut()
    if args.foxglove:
        refuse_existing(args.foxglove, args.force, "--foxglove")
        counts = export_foxglove(args.bag, args.foxglove, args.max_points, left_out)
        print(f"wrote {args.foxglove}: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v))
    else:
        args.storage = args.storage or "mcap"
        counts = export_ros2(args.bag, args.ros2, args.storage, left_out)
        print(f"wrote {args.ros2} ({args.storage}): {sum(counts.values())} messages on {len(counts)} topics")
    # a bag with malformed or unwritable messages was exported without a word, so it looked whole (a view review)
    note = left_out.note()
    if note:
        print(f"warning: {note}", file=sys.stderr)
    return 0
