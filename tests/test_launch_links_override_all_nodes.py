"""Review (launch area): a bare `links:=[...]` on a launch file with a top-level `links:` does not reach a node
whose entry sets its own `links`, though docs/streaming.md says "`key:=value` sets it on every node whose launch
entry has it" (and `scenario:=` was changed to do exactly that: "every node that sets its own follows too").

    links: all
    nodes: [scar, channel, monitor with params {links: [Car1-Car2, Car2-Car1]}]
    somv2v launch FILE --check links:=[Car3-Car6,Car6-Car3]
    -> scar and channel run Car3-Car6, Car6-Car3; the monitor still shows Car1-Car2, Car2-Car1, links the graph no
       longer carries ("(no data)" for ever), without a word.

runtime/launch_file.py apply_overrides: `if k == "links" and spec.links is not None: spec.links = v; continue`
skips the nodes that have the key.
"""
from runtime.launch_file import parse_launch, resolve

DOC = """links: all
nodes:
  - node: scar
  - node: channel
  - node: monitor
    params: {links: [Car1-Car2, Car2-Car1], period_s: 2.0}
"""


def test_a_bare_links_override_reaches_every_node_whose_entry_sets_links():
    spec = resolve(parse_launch(DOC, "mixed.yaml"), ["links:=[Car3-Car6, Car6-Car3]"])
    got = {n.name: n.params.get("links") for n in spec.nodes}
    assert got["scar"] == got["channel"] == ["Car3-Car6", "Car6-Car3"], got
    assert got["monitor"] == ["Car3-Car6", "Car6-Car3"], f"the monitor kept its own links: {got}"
