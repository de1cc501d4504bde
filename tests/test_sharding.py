"""Sharding by one parameter (issue 13): the launch file lists the links once, `workers: N` splits
a node's links among N processes, and every link is served exactly once."""
import pytest

from runtime.launch_file import LaunchError, parse_launch, resolve
from runtime.sharding import ShardError, shard
from somv2v.world.scenario import load_scenario

ALL = [ln.name for ln in load_scenario().links]
DOC = """
links: all
nodes:
  - {node: scar, params: {workers: %d}}
  - {node: channel, params: {vtd: high, workers: %d}}
  - {node: monitor, params: {period_s: 1.0}}
"""


def shards(spec, node):
    return [n.params["links"] for n in spec.nodes if n.node == node]


@pytest.mark.parametrize("scar_w,chan_w", [(1, 1), (2, 2), (3, 5), (9, 18)])
def test_workers_split_every_link_exactly_once(scar_w, chan_w):
    spec = resolve(parse_launch(DOC % (scar_w, chan_w)), [])
    for node, w in (("scar", scar_w), ("channel", chan_w)):
        parts = shards(spec, node)
        assert len(parts) == w and all(parts)
        flat = [l for p in parts for l in (ALL if p == "all" else p)]
        assert sorted(flat) == sorted(ALL)
        sizes = [len(p) if p != "all" else len(ALL) for p in parts]
        assert max(sizes) - min(sizes) <= (2 if node == "scar" else 1)   # even, to the unit (a pair or a link)
    names = [n.name for n in spec.nodes]
    assert len(set(names)) == len(names)
    assert shards(spec, "monitor") == ["all"]   # the top-level links reach every node that takes links
    assert all("workers" not in n.params for n in spec.nodes)   # not passed on to the nodes


def test_scar_keeps_both_directions_of_a_pair_in_one_process():
    spec = resolve(parse_launch(DOC % (4, 1)), [])
    for part in shards(spec, "scar"):
        for l in part:
            a, b = l.split("-")
            assert f"{b}-{a}" in part


def test_workers_is_a_command_line_override():
    spec = resolve(parse_launch(DOC % (1, 1)), ["scar.workers:=2", "channel.workers:=3"])
    assert [n.name for n in spec.nodes] == ["scar_0", "scar_1", "channel_0", "channel_1", "channel_2", "monitor"]
    spec = resolve(parse_launch(DOC % (1, 2)), ["links:=[Car1-Car2, Car2-Car1, Car1-Car3]"])
    assert shards(spec, "channel") == [["Car1-Car2", "Car2-Car1"], ["Car1-Car3"]]


@pytest.mark.parametrize("bad,why", [("scar.workers:=0", "integer >= 1"), ("scar.workers:=10", "more than the 9"),
                                     ("monitor.workers:=2", "for channel and scar"),
                                     ("links:=[Car1-Car2, Nobody-Car1]", "not in the scenario"),
                                     ("scar.workers:=yes", "integer")])
def test_bad_sharding_stops_with_one_clear_error(bad, why):
    with pytest.raises(LaunchError, match=why):
        resolve(parse_launch(DOC % (1, 1)), [bad])


def test_shard_balances_units_contiguously():
    links = [f"A{i}-B{i}" for i in range(7)]
    assert shard(links, 3, by_pair=False) == [links[0:2], links[2:5], links[5:7]]
    pairs = ["A-B", "B-A", "A-C", "C-A", "B-C"]
    assert shard(pairs, 2, by_pair=True) == [["A-B", "B-A", "A-C", "C-A"], ["B-C"]] or \
        shard(pairs, 2, by_pair=True) == [["A-B", "B-A"], ["A-C", "C-A", "B-C"]]
    with pytest.raises(ShardError):
        shard(links, 8, by_pair=False)


def test_bad_top_level_links_is_refused():
    with pytest.raises(LaunchError, match="links:"):
        parse_launch("links: 3\nnodes: [{node: scar}]")


def test_a_top_level_scenario_reaches_every_node_that_takes_one_and_its_links_shard():
    """`scenario: FILE` once (or `scenario:=FILE` on the command line) moves the whole graph to another layout;
    before, a bare `scenario:=` was refused unless a node set one, so each node needed NODE.scenario:=."""
    doc = "scenario: crossroad_72\n" + DOC % (2, 2) + "  - {node: lidar_sim, params: {vtd: high}}\n" \
          "  - {node: recorder, params: {output: x.mcap}}\n"
    spec = resolve(parse_launch(doc), [])
    by = {n.name: n.params for n in spec.nodes}
    assert all(by[k]["scenario"] == "crossroad_72" for k in ("scar_0", "scar_1", "channel_0", "channel_1",
                                                              "monitor", "lidar_sim"))
    assert "scenario" not in by["recorder"]   # a node that takes none gets none
    all72 = [ln.name for ln in load_scenario("crossroad_72").links]
    assert sorted(by["channel_0"]["links"] + by["channel_1"]["links"]) == sorted(all72)   # its links, not the default's
    # the command line: the whole graph, including a node that names its own
    doc = DOC % (1, 2) + "  - {node: lidar_sim, params: {vtd: high, scenario: crossroad}}\n"
    spec = resolve(parse_launch(doc), ["scenario:=crossroad_72"])
    assert {n.params.get("scenario") for n in spec.nodes} == {"crossroad_72"}
    assert sum(len(n.params["links"]) for n in spec.nodes if n.node == "channel") == 72


@pytest.mark.parametrize("doc,override,why", [("scenario: [a]\n", [], "should be the path of a scenario file"),
                                              ("", ["scenario:=3"], "should be the path of a scenario file")])
def test_a_bad_top_level_scenario_is_refused(doc, override, why):
    with pytest.raises(LaunchError, match=why):
        resolve(parse_launch(doc + DOC % (1, 1)), override)


@pytest.mark.parametrize("name", ["crossroad", "crossroad_view", "crossroad_72"])
def test_the_shipped_launch_files_play_a_world_at_its_own_rate(name):
    """A probe of other layouts: the launch files set lidar_sim's rate_hz: 10, so a 20 Hz scenario played at half
    speed (and a 5 Hz one at double), with the monitor showing 10.0 Hz. The simulator's default is the
    scenario's rate."""
    from pathlib import Path

    from runtime.launch_file import load_launch
    root = Path(__file__).resolve().parent.parent
    spec = resolve(load_launch(str(root / "launch" / f"{name}.yaml")), [])
    sims = [n for n in spec.nodes if n.node == "lidar_sim"]
    assert sims and all("rate_hz" not in n.params for n in sims)
