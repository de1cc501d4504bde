"""`somv2v launch FILE [overrides]`: start every node of a launch file."""


def register(sub, name="launch"):
    p = sub.add_parser(name, help="start the nodes of a YAML launch file",
                       description="Start each node of FILE as its own process. Overrides: NODE.key:=value, "
                                   "key:=value (every node that sets key), /topic:=/other, NODE./topic:=/other; "
                                   "NODE.workers:=N shares a scar or channel node's links among N processes. "
                                   "A bare name finds a shipped file: `somv2v launch crossroad`.")
    p.add_argument("file", nargs="?", default="launch/crossroad.yaml", help="launch file (default launch/crossroad.yaml)")
    p.add_argument("overrides", nargs="*", metavar="NODE.key:=value")
    p.add_argument("--check", action="store_true",
                   help="only validate the file and every node's parameters (each node checks its own, and the files "
                        "they name, without starting), and print the plan")
    p.set_defaults(func=_launch)


def _launch(args):
    from .launch_file import LaunchError, load_launch, resolve
    from .launcher import Launcher, check_nodes
    spec = resolve(load_launch(args.file), args.overrides)
    if args.check:
        # the nodes' own checks as well: a bad `lidar_sim.rate_hz:=abc` passed the file's check and then
        # stopped the real launch (a probe, twentieth session)
        failed = check_nodes(spec)
        if failed:
            raise LaunchError("; ".join(f"{node}: {line.removeprefix(node + ': ')}" for node, line in failed))
        from .params import to_assignments
        for n in spec.nodes:
            flags = " respawn" if n.respawn else ""
            print(f"{n.name}: {n.node} {' '.join(to_assignments(n.params, n.remap))}{flags}")
        return 0
    return Launcher(spec).run()
