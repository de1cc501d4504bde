"""`somv2v bag export`: a somv2v bag -> a Foxglove MCAP (well-known schemas) or a ROS 2 bag.

Both are written beside the output under a temporary name and renamed once complete.
Foxglove: the same topics and schemas as the live `foxglove` node (somv2v/view/publisher.py),
log time = the message's publish time in the bag. A ChannelState's latency is written when
the bag was recorded live (its log time is then the recorder's receive time).
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import msgs
from somv2v.io.errors import LogFormatError, need

from .bag import iter_bag


def _messages(bag, topics=None):
    """(topic, message, publish_time_ns, log_time_ns) of the somv2v messages of a bag in publish-time order,
    one at a time (iter_bag: chunk by chunk), skipping malformed ones."""
    bad = 0
    for m in iter_bag(bag, topics):
        try:
            yield m.topic, msgs.decode(m.payload), m.publish_time_ns, m.log_time_ns
        except msgs.MessageError:
            bad += 1


def export_foxglove(bag, output, max_points: int = 0) -> dict:
    foxglove = need("foxglove", "bag export --foxglove")
    from somv2v.view.publisher import ViewPublisher

    from .bag import check_output_file, finish_output
    out = check_output_file(output, "--foxglove")
    out.parent.mkdir(parents=True, exist_ok=True)
    # Two passes, each streaming: the first for the vehicles and links the view is set up with, the second
    # writes. The export held every decoded message in a list (about 3x the bag in memory; a 10-minute
    # recording of six LiDARs is ~7 GB), for these three sets.
    vehicles, links, sampled, n = set(), set(), set(), 0
    for topic, m, _, _ in _messages(bag):
        n += 1
        if type(m).__name__ == "LidarScan":
            vehicles.add(m.vehicle)
        else:
            links.add(m.link)
            if topic.endswith("/scatterers"):
                sampled.add(m.link)
    if not n:
        raise LogFormatError(f"bag {bag}: no somv2v messages to export")
    vehicles, links = sorted(vehicles), sorted(links)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent)
    os.close(fd)
    try:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx)
        view = ViewPublisher(ctx, links or _links_of(vehicles), max_points)
        for topic, m, t_pub, t_log in _messages(bag):
            kind = type(m).__name__
            if kind == "LidarScan":
                view.scan(m, t_pub)
                view.frame_done(vehicles, t_pub)
            elif kind == "ScattererMap":
                # a link's sampled scatterers (channel node) when the bag has them, else ScaR's density map
                if topic.endswith("/scatterers") or m.link not in sampled:
                    view.scatterers(m, t_pub)
            elif kind == "ChannelState":
                first = min((s.pub_time_ns for s in m.sources), default=0)
                live = first > 0 and t_log > first and t_log != t_pub
                view.channel(m, (t_log - first) / 1e6 if live else None, t_pub)
        counts = dict(view.counts)
        view.close()
        writer.close()
        finish_output(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return counts


def _links_of(vehicles):
    return [f"{a}-{b}" for a in vehicles for b in vehicles if a != b]


def export_ros2(bag, output, storage: str = "mcap") -> dict:
    from somv2v.io.ros2_export import write_ros2
    out = Path(output)
    if out.exists():
        raise LogFormatError(f"{out}: exists (a ROS 2 bag is a new directory; remove it first)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        inner = tmpdir / out.name
        counts = write_ros2(inner, ((t, m, tp) for t, m, tp, _ in _messages(bag)), storage)
        if not counts:
            raise LogFormatError(f"bag {bag}: no somv2v messages to export")
        # rosbag2 names its storage file after the directory: keep that name when moving it into place
        os.replace(inner, out)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return counts
