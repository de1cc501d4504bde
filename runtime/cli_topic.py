"""`somv2v topic list | info | echo | hz`: introspection of the live bus through the master."""
from __future__ import annotations

import os
import sys
import time


def register(sub, name="topic"):
    p = sub.add_parser(name, help="list / info / echo / hz of live topics")
    tsub = p.add_subparsers(dest="topic_cmd", metavar="list|info|echo|hz", required=True)
    lp = tsub.add_parser("list", help="topics with type, publishers, subscribers and counters")
    lp.add_argument("-v", "--verbose", action="store_true", help="also the nodes on each topic")
    lp.set_defaults(func=_list)
    ip = tsub.add_parser("info", help="one topic: its type(s), and each publisher and subscriber with its counters")
    ip.add_argument("topic")
    ip.set_defaults(func=_info)
    ep = tsub.add_parser("echo", help="print messages of a topic")
    ep.add_argument("topic")
    ep.add_argument("-n", "--count", type=int, default=0, help="stop after N messages")
    ep.add_argument("--full", action="store_true", help="print whole arrays")
    ep.add_argument("--timeout", type=float, default=0, help="give up after S seconds (0 = never)")
    ep.set_defaults(func=_echo)
    hp = tsub.add_parser("hz", help="message rate (and latency) of topics")
    hp.add_argument("topics", nargs="+")
    hp.add_argument("--window", type=float, default=1.0, help="print every S seconds")
    hp.add_argument("--duration", type=float, default=0, help="stop after S seconds (0 = never)")
    hp.set_defaults(func=_hz)


def _nodes():
    from .master import require_master
    return require_master()["nodes"]


def _list(args):
    from .introspect import topics_table
    nodes = _nodes()
    table = topics_table(nodes)
    if not table:
        print("no topics")
        return 0
    w = max(len(t) for t in table)
    print(f"{'topic':<{w}}  {'type':<13} {'pub':>3} {'sub':>3} {'sent':>7} {'recv':>7} {'dropped':>7} {'malformed':>9}")
    for topic, r in table.items():
        ty = r["type"] or ("|".join(r["types"]) if r["types"] else "?")
        print(f"{topic:<{w}}  {ty:<13} {len(r['publishers']):>3} {len(r['subscribers']):>3} "
              f"{r['sent']:>7} {r['received']:>7} {r['dropped']:>7} {r['malformed']:>9}")
        if args.verbose:
            subs = [f"{n} (prefix {r['prefix_subscribers'][str(n)]!r})" if str(n) in r["prefix_subscribers"] else str(n)
                    for n in r["subscribers"]]
            print(f"    publishers: {', '.join(r['publishers']) or '-'}; subscribers: {', '.join(subs) or '-'}")
    mixed = {t: r for t, r in table.items() if len(r["types"]) > 1}
    for topic, r in mixed.items():
        who = ", ".join(f"{ty} from {n}" for n, ty in r["publisher_types"].items())
        print(f"\nwarning: {topic} has publishers of different types ({who}): a subscriber of one type counts "
              f"the other's messages as malformed")
    import msgs
    unknown = {t: sorted(ty for ty in r["types"] if ty not in msgs.types.MESSAGE_TYPES) for t, r in table.items()}
    for topic, tys in unknown.items():
        if tys:   # a raw client's typo in its heartbeat: no somv2v node can read it (a client probe, 22nd session)
            print(f"\nwarning: {topic} is published as {', '.join(tys)}, not a somv2v message type "
                  f"({', '.join(msgs.types.MESSAGE_TYPES)}): somv2v subscribers of it count every message as malformed")
    _print_node_counters(nodes)
    return 0


def _info(args):
    """As `ros2 topic info -v`: the type, then each node on the topic and its counters."""
    from somv2v.errors import SomError
    from .introspect import covering_prefix
    from .transport import full_name
    topic = full_name(args.topic)
    nodes = _nodes()
    pubs = [(n, n["pubs"][topic]) for n in nodes if topic in (n.get("pubs") or {})]
    subs = [(n, n["subs"][topic]) for n in nodes if topic in (n.get("subs") or {})]
    if not pubs and not subs:
        raise SomError(f"{topic}: no live node publishes or subscribes to it (`somv2v topic list` shows the topics)")
    # nodes whose prefix subscription covers the topic are its subscribers too (they were left out, shown only
    # in `node info`: a client probe, 23rd session); their counters are the whole prefix's
    listed = {id(n) for n, _ in subs}
    by_prefix = []
    for n in nodes:
        k = None if id(n) in listed else covering_prefix(n.get("subs"), topic)
        if k is not None:
            by_prefix.append((n, k, n["subs"][k]))
    types = sorted({str(c.get("type")) for _, c in pubs + subs if c.get("type")})
    print(f"{topic}\ntype: {' | '.join(types) or '?'}" + ("  (publishers disagree)" if len({str(c.get('type')) for _, c in pubs}) > 1 else ""))
    print(f"publishers: {len(pubs)}")
    for n, c in pubs:
        print(f"  {n.get('node')} (pid {n.get('pid', '?')}): {c.get('type')}, sent {c.get('sent', 0)}, "
              f"oversize {c.get('oversize', 0)}")
    print(f"subscribers: {len(subs) + len(by_prefix)}")
    for n, c in subs:
        print(f"  {n.get('node')} (pid {n.get('pid', '?')}): {c.get('type') or 'any type'}, received "
              f"{c.get('received', 0)}, dropped {c.get('dropped', 0)}, malformed {c.get('malformed', 0)}, "
              f"publishers known {c.get('publishers', '?')}")
    for n, k, c in by_prefix:
        print(f"  {n.get('node')} (pid {n.get('pid', '?')}): prefix {k!r}, {c.get('type') or 'any type'}; for "
              f"all of {k!r}: received {c.get('received', 0)}, dropped {c.get('dropped', 0)}, malformed "
              f"{c.get('malformed', 0)}, publishers known {c.get('publishers', '?')}")
    return 0


def _print_node_counters(nodes) -> None:
    """Per node: messages it rejected (implausible stamp or content) and time jumps it reset on."""
    from .introspect import node_counters
    counters = node_counters(nodes)
    if not counters:
        return
    w = max(len(str(n)) for n in counters)
    print(f"\n{'node':<{w}}  {'rejected':>8} {'time_jumps':>10}  other")
    for name, c in counters.items():
        other = ", ".join(f"{k} {v}" for k, v in c.items() if k not in ("rejected", "time_jumps"))
        print(f"{name:<{w}}  {c.get('rejected', 0):>8} {c.get('time_jumps', 0):>10}  {other}")


def _seconds(what: str, v: float, positive: bool = False) -> None:
    from somv2v.errors import SomError
    if not (v > 0 if positive else v >= 0) or v == float("inf"):
        raise SomError(f"{what} {v:g}: give seconds{', above 0' if positive else ' (0 = never)'}")


def _topic_type(topic: str, nodes) -> str | None:
    from .introspect import topics_table
    return topics_table(nodes).get(topic, {}).get("type")


def _topic_arg(topic: str, what: str) -> str:
    """A topic as typed, as the bus names it: a relative name is in the root namespace (`links/A-B/channel` is
    /links/A-B/channel, as `topic info` and Node.subscribe take it; hz keyed its counts by the name as typed and
    crashed: an ops review), and a name that is not text (a stray byte from the shell) is one line."""
    from somv2v.errors import SomError

    from .transport import full_name
    try:
        topic.encode()
    except UnicodeEncodeError:
        raise SomError(f"{what}: topic {topic!r} is not UTF-8 text") from None
    return full_name(topic)


def _warn_unpublished(what: str, topics, nodes) -> None:
    """Say which topics nobody publishes yet: echo and hz take exact names, as `ros2 topic echo/hz` do, and
    waiting in silence on "/links/" (or printing 0.00 Hz for a typo: an ops review) helped nobody."""
    published = {t for n in nodes for t in (n.get("pubs") or {})}
    for t in topics:
        if t not in published:
            print(f"{what}: no publisher of {t} yet ({what} takes exact topic names: `somv2v topic list`); waiting",
                  file=sys.stderr)


def _echo(args):
    from somv2v.errors import SomError

    from .introspect import describe
    from .transport import Node
    args.topic = _topic_arg(args.topic, "echo")
    if args.count < 0:
        raise SomError(f"echo: -n {args.count}: must be >= 0 (0 = until Ctrl-C)")
    _seconds("echo: --timeout", args.timeout)
    nodes = _nodes()
    _warn_unpublished("echo", [args.topic], nodes)
    with Node(f"_echo_{os.getpid()}") as node:
        node.subscribe(args.topic, _topic_type(args.topic, nodes))
        n, end = 0, (time.monotonic() + args.timeout if args.timeout else None)
        while args.count == 0 or n < args.count:
            if end and time.monotonic() > end:
                # --timeout bounds the whole echo: with messages printed that is not a failure
                if n:
                    return 0
                print(f"no message on {args.topic} in {args.timeout:g} s", file=sys.stderr)
                return 1
            for topic, msg, recv_ns in node.poll(0.2):
                print(f"--- {topic} ({type(msg).__name__})")
                print(describe(msg, args.full))
                sys.stdout.flush()
                n += 1
                if args.count and n >= args.count:
                    break
    return 0


def hz_of(arrivals: list, before: int | None) -> float:
    """The rate of a window's receive times (ns) as `ros2 topic hz` gives it: 1 / the mean interval between
    messages, counting from the window before's last one. The count over the window's length was off by one
    message a window (windows end on a poll, not on a message: 6.7 and 13.3 Hz of a steady 10 Hz at 0.25 s)."""
    times = ([before] if before is not None else []) + list(arrivals)
    if len(times) < 2 or times[-1] <= times[0]:
        return 0.0
    return (len(times) - 1) / ((times[-1] - times[0]) / 1e9)


def _hz(args):
    from .introspect import latency_ms
    from .transport import Node
    for what, v in (("--window", args.window), ("--duration", args.duration)):
        _seconds(f"hz: {what}", v, positive=what == "--window")
    args.topics = list(dict.fromkeys(_topic_arg(t, "hz") for t in args.topics))   # `hz T T` printed T twice
    nodes = _nodes()
    _warn_unpublished("hz", args.topics, nodes)
    with Node(f"_hz_{os.getpid()}") as node:
        for t in args.topics:
            node.subscribe(t, _topic_type(t, nodes))
        t_start = last = time.monotonic()
        arrivals = {t: [] for t in args.topics}   # receive times (ns) in this window
        before = {t: None for t in args.topics}   # the last arrival of the windows before
        lat = {t: [] for t in args.topics}

        def report(now) -> None:
            for t in args.topics:
                l = sorted(lat[t])
                extra = f"  latency p50 {l[len(l) // 2]:.1f} ms max {l[-1]:.1f} ms" if l else ""
                st = node.subs[t]
                print(f"{t}: {hz_of(arrivals[t], before[t]):.2f} Hz{extra}  (malformed {st.malformed})")
                if arrivals[t]:
                    before[t] = arrivals[t][-1]
                arrivals[t], lat[t] = [], []
            sys.stdout.flush()

        while not args.duration or time.monotonic() - t_start < args.duration:
            for topic, msg, recv_ns in node.poll(0.1):
                arrivals[topic].append(recv_ns)
                lat[topic].append(latency_ms(msg, recv_ns))
            now = time.monotonic()
            if now - last >= args.window:
                report(now)
                last = now
        if args.duration and any(arrivals.values()):   # the stop ends a window too (--duration 0.5 said nothing)
            report(time.monotonic())
    return 0
