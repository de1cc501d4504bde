"""Review (launch area): a node name with a dot is accepted by the launch file, but no `NODE.key:=value` override
can reach that node: apply_overrides splits the target at the first dot.

    nodes: [{node: monitor, name: mon.v2}]
    somv2v launch FILE mon.v2.period_s:=3
    -> somv2v launch: override 'mon.v2.period_s:=3': no node named 'mon' in FILE (nodes: mon.v2)

Either the name should be refused (ROS 2 node names are letters, digits and _; runtime/launch_file.py
parse_launch only refuses '/' and ' ') or the override should find it.
"""
from runtime.launch_file import LaunchError, parse_launch, resolve


def test_a_dotted_node_name_is_refused_or_reachable_by_an_override():
    doc = "nodes:\n  - node: monitor\n    name: mon.v2\n    params: {period_s: 2.0}\n"
    try:
        spec = parse_launch(doc, "l.yaml")
    except LaunchError:
        return   # refused at once: fine
    spec = resolve(spec, ["mon.v2.period_s:=3"])
    assert spec.nodes[0].params["period_s"] == 3
