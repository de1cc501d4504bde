"""Review (launch area): a link listed twice is refused by `somv2v launch` (runtime/sharding.py resolve_links)
but taken by the nodes themselves (nodes/scar.py select_links, which channel and foxglove share too).

    somv2v run scar links:=[Car1-Car2,Car1-Car2]   # with a channel and two scans at 10 Hz
    -> /links/Car1-Car2/density is published twice a frame (sent 502 in ~25 s, 20 Hz), the channel
       counts every second map as `rejected` (151 in 15 s) and the topic shows `dropped 100`.

Expected: the same one-line refusal as the launch ("a link is listed twice").
"""
import pytest

from somv2v.errors import SomError


def test_select_links_refuses_a_link_listed_twice():
    from nodes.scar import select_links
    from somv2v.world.scenario import load_scenario
    sc = load_scenario()
    with pytest.raises(SomError, match="twice"):
        got = select_links(sc, ["Car1-Car2", "Car2-Car1", "Car1-Car2"])
        pytest.fail(f"select_links took a duplicate: {[g[0] for g in got]}")
