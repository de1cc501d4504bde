"""`somv2v run NODE [key:=value ...] [/topic:=/other ...]`: one node in the foreground."""
from .registry import NODE_TYPES


def register(sub, name="run"):
    p = sub.add_parser(name, help="run one node in the foreground",
                       description="Run one node. Parameters as key:=value (YAML values), remaps as /from:=/to.")
    p.add_argument("node", choices=sorted(NODE_TYPES), metavar="NODE", help=", ".join(sorted(NODE_TYPES)))
    p.add_argument("args", nargs="*", metavar="key:=value")
    p.set_defaults(func=_run)


def _run(args):
    from .params import parse_assignments
    from .runner import run
    params, remaps, name = parse_assignments(args.args)
    return run(args.node, params, remaps, name)
