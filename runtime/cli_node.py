"""`somv2v node list | info NODE`: the live nodes, as `ros2 node list / info` shows them (through the master)."""
from __future__ import annotations


def register(sub, name="node"):
    p = sub.add_parser(name, help="list / info of live nodes")
    nsub = p.add_subparsers(dest="node_cmd", metavar="list|info", required=True)
    lp = nsub.add_parser("list", help="live nodes: name, pid, host, topics, seconds since their last heartbeat")
    lp.set_defaults(func=_list)
    ip = nsub.add_parser("info", help="one node's publishers and subscriptions with their counters")
    ip.add_argument("node", help="node name (as `node list` shows it)")
    ip.set_defaults(func=_info)


def _nodes():
    from .master import require_master
    return require_master()["nodes"]


def _list(args):
    nodes = sorted(_nodes(), key=lambda n: str(n.get("node")))
    if not nodes:
        print("no nodes")
        return 0
    w = max(len(str(n.get("node"))) for n in nodes)
    print(f"{'node':<{w}}  {'pid':>7} {'host':<16} {'pubs':>4} {'subs':>4} {'age s':>6}")
    for n in nodes:
        print(f"{str(n.get('node')):<{w}}  {str(n.get('pid', '?')):>7} {str(n.get('host', '?'))[:16]:<16} "
              f"{len(n.get('pubs') or {}):>4} {len(n.get('subs') or {}):>4} {float(n.get('age_s', 0.0)):>6.1f}")
    return 0


def _info(args):
    from somv2v.errors import SomError
    nodes = _nodes()
    mine = [n for n in nodes if n.get("node") == args.node or n.get("node") == args.node.lstrip("/")]
    if not mine:
        names = ", ".join(sorted({str(n.get("node")) for n in nodes})) or "none"
        raise SomError(f"no live node named {args.node!r} (live: {names})")
    for n in mine:   # a name may be live twice for a moment (a respawn overlapping its dead self)
        print(f"{n.get('node')}  (pid {n.get('pid', '?')} on {n.get('host', '?')}, heard {float(n.get('age_s', 0)):.1f} s ago)")
        for title, key, fields in (("publishers", "pubs", ("type", "sent", "dropped", "oversize")),
                                   ("subscriptions", "subs", ("type", "received", "dropped", "malformed"))):
            table = n.get(key) or {}
            print(f"  {title}:" + ("" if table else " none"))
            for topic, c in sorted(table.items()):
                print(f"    {topic}  " + "  ".join(f"{f} {c.get(f)}" for f in fields if c.get(f) is not None))
        counters = n.get("counters") or {}
        if counters:
            print("  counters: " + ", ".join(f"{k} {v}" for k, v in sorted(counters.items())))
    return 0
