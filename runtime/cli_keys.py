"""`somv2v keys generate DIR NAME ...`: CURVE key pairs for an authenticated bus (runtime/curve.py)."""
from __future__ import annotations


def register(sub, name="keys"):
    p = sub.add_parser(name, help="CURVE keys for an authenticated bus across hosts",
                       description="Key directory for SOMV2V_CURVE_KEYS: every NAME.key in it is an allowed peer; "
                                   "a process uses NAME.key_secret with SOMV2V_CURVE_NAME=NAME (the master: master).")
    ksub = p.add_subparsers(dest="keys_cmd", metavar="generate", required=True)
    g = ksub.add_parser("generate", help="write NAME.key (public) and NAME.key_secret for each name")
    g.add_argument("directory")
    g.add_argument("names", nargs="*", default=["node"], metavar="NAME",
                   help="key names (default: node; a master pair is added when the directory has none)")
    g.set_defaults(func=_generate)


def _generate(args):
    from .curve import generate
    for path in generate(args.directory, args.names):
        print(path)
    return 0
