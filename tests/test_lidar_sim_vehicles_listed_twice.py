"""Review of the simulated sensor: a vehicle named twice in lidar_sim's / bag sim's `vehicles` was scanned and
published twice a frame on its topic with the same header.seq (msgs/README.md: seq is +1 for each message a
publisher sends on the topic). Fixed: the list is refused in one line (SomError), or each topic gets one
message a frame."""

import collections

import msgs
import pytest

from somv2v.errors import SomError


def test_vehicle_listed_twice_is_refused_or_published_once_a_frame(tmp_path):
    from nodes.lidar_sim import simulate_to_bag
    from runtime.bag import iter_bag
    out = tmp_path / "dup.mcap"
    try:
        simulate_to_bag(out, seconds=0.3, vehicles=["Car1", "Car1"])
    except SomError:
        return   # refused: fine
    seqs = collections.defaultdict(list)
    for it in iter_bag(out):
        seqs[it.topic].append(msgs.decode(it.payload).header.seq)
    for topic, s in seqs.items():
        assert s == list(range(len(s))), f"{topic}: seq {s}, not +1 a message (the vehicle was listed twice)"
