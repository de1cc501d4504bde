"""Sharding by one parameter: a launch entry with ``workers: N`` becomes N processes, each with its
share of the links (issue 13). Pure: no processes, no transport.

    links: all                  # top level: the links of the whole graph, once (or a list of names)
    nodes:
      - node: scar
        params: {workers: 2}    # -> scar_0, scar_1
      - node: channel
        params: {workers: 2}    # -> channel_0, channel_1

- Nodes that take links (scar, channel, monitor, foxglove) and set none get the top-level ``links``; those
  that take a scenario (the same and lidar_sim) and set none, the top-level ``scenario``.
- ``scar`` shards by unordered pair: A->B and B->A stay in one process, which computes and infers
  their shared features once. Other nodes shard by link. Shards are contiguous in the scenario's
  link order and as even as the unit allows.
- ``workers: 1`` (the default) keeps the one process and its name.
"""
from __future__ import annotations

import copy

from somv2v.errors import SomError

from .params import short_repr

LINK_NODES = {"scar", "channel", "monitor", "foxglove"}   # node types that take a `links` parameter
SCENARIO_NODES = LINK_NODES | {"lidar_sim"}                # and those that take a `scenario`
SHARDABLE = {"scar", "channel"}
PAIR_SHARDED = {"scar"}


class ShardError(SomError):
    pass


def resolve_links(links, scenario=None) -> list[str]:
    """`all` -> the scenario's link names; a list is checked against them."""
    from somv2v.world.scenario import load_scenario
    names = [ln.name for ln in load_scenario(scenario).links]
    if links == "all":
        return names
    if not isinstance(links, list) or not links or not all(isinstance(x, str) for x in links):
        raise ShardError(f"links {short_repr(links)}: should be all or a non-empty list of link names")
    unknown = [x for x in links if x not in names]
    if unknown:
        raise ShardError(f"links {short_repr(unknown)} are not in the scenario (have {', '.join(names)})")
    if len(set(links)) != len(links):
        raise ShardError(f"links {short_repr(links)}: a link is listed twice")
    return list(links)


def _even(units: list[list[str]], n: int) -> list[list[str]]:
    """Contiguous groups of the units, n of them (n <= len(units)), balanced by the links they hold:
    a group closes before a unit that would take it further past its share than it is short of it."""
    total = sum(len(u) for u in units)
    out, cur, done = [], [], 0
    for i, u in enumerate(units):
        groups_left = n - len(out) - 1            # groups still to open after the current one
        units_left = len(units) - i               # this unit included
        target = total * (len(out) + 1) / n
        if cur and groups_left > 0 and (units_left == groups_left or done + len(u) - target > target - done):
            out.append(cur)
            cur = []
        cur = cur + u
        done += len(u)
    out.append(cur)
    return out


def shard(links: list[str], n: int, by_pair: bool) -> list[list[str]]:
    """n shards of ``links`` (each non-empty). by_pair: both directions of a pair go to one shard."""
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ShardError(f"workers: {n!r} should be an integer >= 1")
    if by_pair:
        units, index = [], {}
        for name in links:
            key = tuple(sorted(name.split("-", 1)))
            if key not in index:
                index[key] = len(units)
                units.append([])
            units[index[key]].append(name)
    else:
        units = [[x] for x in links]
    if n > len(units):
        raise ShardError(f"workers: {n} is more than the {len(units)} "
                         f"{'link pairs' if by_pair else 'links'} to share")
    return _even(units, n)


def expand(spec) -> None:
    """Apply the top-level ``links`` and expand every ``workers: N`` entry of a LaunchSpec, in place."""
    nodes = []
    for n in spec.nodes:
        if n.node in SCENARIO_NODES and "scenario" not in n.params and getattr(spec, "scenario", None) is not None:
            n.params["scenario"] = spec.scenario
        if n.node in LINK_NODES and "links" not in n.params and spec.links is not None:
            n.params["links"] = copy.deepcopy(spec.links)
        if (n.node == "lidar_sim" and n.params.get("vehicles", "links") == "links" and isinstance(spec.links, list)
                and all(isinstance(x, str) for x in spec.links)):
            # `vehicles: links` meant the scenario's links, not the graph's: a launch of 4 links among 3 vehicles
            # simulated (and recorded) all six (a restart probe, 23rd session)
            n.params["vehicles"] = sorted({v for ln in spec.links for v in ln.split("-")})
        workers = n.params.pop("workers", 1)
        if n.node in LINK_NODES and isinstance(n.params.get("links"), list):
            resolve_links(n.params["links"], n.params.get("scenario"))   # refused here, not by a started node
        if workers == 1 and not isinstance(workers, bool):
            nodes.append(n)
            continue
        if n.node not in SHARDABLE:
            raise ShardError(f"node {n.name}: workers: is for {' and '.join(sorted(SHARDABLE))} nodes, "
                             f"not {n.node}")
        links = resolve_links(n.params.get("links", "all"), n.params.get("scenario"))
        for i, part in enumerate(shard(links, workers, n.node in PAIR_SHARDED)):
            w = copy.deepcopy(n)
            w.name, w.params["links"] = f"{n.name}_{i}", part
            nodes.append(w)
    names = [n.name for n in nodes]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise ShardError(f"node name(s) {dup} used twice after expanding workers")
    spec.nodes = nodes
