"""Review (msgs/README.md against what the nodes reject): the spec's Scalars section says floats "may be any
IEEE value on the wire; which non-finite values a message may carry is a rule of its type, below (the nodes
count the others as `rejected`)", and the type tables give such rules (LidarScan: pose, velocity and points
finite; ChannelState: every array finite). The ScattererMap table gives none, and the LidarScan table none
beyond finiteness, yet channel rejects a map with a NaN density or a negative n_valid (nodes/channel.py
map_problem) and scar a scan whose pose is a real log's UTM metres (somv2v/input_guard.py check_scan, 10 km).
A stranger writing a producer from the spec alone has every such message counted `rejected`."""
from pathlib import Path

import numpy as np

import msgs
from msgs import examples
from nodes.channel import map_problem
from somv2v.input_guard import check_scan

README = Path(msgs.__file__).resolve().parent / "README.md"


def _section(start: str, end: str) -> str:
    text = README.read_text()
    return text[text.index(start):text.index(end)]


def _row(section: str, key: str) -> str:
    return next(line for line in section.splitlines() if line.startswith(f"| `{key}`"))


def test_a_scatterer_map_with_a_nan_density_is_rejected_but_the_spec_has_no_such_rule():
    m = examples.scatterer_map()
    m.density = m.density.copy()
    m.density[0, 0] = np.nan
    m = msgs.decode(msgs.encode(m))                 # valid on the wire
    assert map_problem(m) is not None               # channel: rejected
    density_row = _row(_section("## ScattererMap", "### Frames"), "density")
    assert "finite" in density_row, f"the spec's density row says nothing of it: {density_row}"


def test_a_negative_n_valid_is_rejected_but_the_spec_gives_no_range():
    m = examples.scatterer_map()
    m.n_valid = -1
    m = msgs.decode(msgs.encode(m))
    assert map_problem(m) is not None
    row = _row(_section("## ScattererMap", "### Frames"), "n_valid")
    assert any(w in row for w in ("≥ 0", ">= 0", "negative", "non-negative")), row


def test_a_scan_in_utm_metres_is_rejected_but_the_spec_says_only_finite():
    s = examples.lidar_scan(n_points=100)
    s.pose = np.array([500_000.0, 5_400_000.0, 1.8, 0.3])   # a real log's UTM map frame (the Frames section)
    s = msgs.decode(msgs.encode(s))
    assert check_scan(s.points, s.pose, s.velocity) is not None   # scar: "pose not finite or beyond 10000 m"
    row = _row(_section("## LidarScan", "## ScattererMap"), "pose")
    assert any(w in row for w in ("km", "10000", "10 000", "10,000", "1e4")), f"no bound in the spec: {row}"
