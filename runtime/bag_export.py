"""`somv2v bag export`: a somv2v bag -> a Foxglove MCAP (well-known schemas) or a ROS 2 bag.

Both are written beside the output under a temporary name and renamed once complete.
Foxglove: the same topics and schemas as the live `foxglove` node (somv2v/view/publisher.py),
log time = the message's publish time in the bag. A ChannelState's latency is written when
the bag was recorded live (its log time is then the recorder's receive time).
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import msgs
from somv2v.io.errors import LogFormatError, need

from .bag import iter_bag


class LeftOut:
    """What an export read of a bag: the messages it took, and those it left out, counted by reason."""

    def __init__(self):
        self.taken = 0
        self.reasons: Counter = Counter()

    def note(self) -> str | None:
        """One line saying which of the bag's messages were left out, and of how many, or None. (Of the bag's
        messages: a LidarScan is three ROS 2 messages, so the export's own count is not it.)"""
        n = sum(self.reasons.values())
        if not n:
            return None
        kinds = "; ".join(f"{k} x{v}" for k, v in self.reasons.most_common(5))
        more = f"; {len(self.reasons) - 5} more kinds" if len(self.reasons) > 5 else ""
        return f"left out {n} of {n + self.taken} messages: {kinds}{more}"


def _messages(bag, left_out: LeftOut, problem=None, topics=None):
    """(topic, message, publish_time_ns, log_time_ns) of the somv2v messages of a bag in publish-time order,
    one at a time (iter_bag: chunk by chunk). Malformed ones, and those `problem(topic, m)` gives a reason for
    (what the target cannot hold), are left out and counted by reason in `left_out`: the command says so."""
    for m in iter_bag(bag, topics):
        try:
            msg = msgs.decode(m.payload)
        except msgs.MessageError:
            left_out.reasons["malformed"] += 1
            continue
        why = problem(m.topic, msg) if problem is not None else None
        if why:
            left_out.reasons[_reason_kind(why)] += 1
            continue
        left_out.taken += 1
        yield m.topic, msg, m.publish_time_ns, m.log_time_ns


def _reason_kind(why: str) -> str:
    """A reason without its numbers (a stamp, a count), so that one kind of problem is counted once."""
    return re.sub(r"-?\d[\d.e+-]*", "N", why)


def _nothing_left(bag, left_out: LeftOut) -> LogFormatError:
    note = left_out.note()
    return LogFormatError(f"bag {bag}: no somv2v messages to export" + (f" ({note})" if note else ""))


def export_foxglove(bag, output, max_points: int = 0, left_out: LeftOut | None = None) -> dict:
    """What was written per kind; what was left out is counted by reason into `left_out`."""
    foxglove = need("foxglove", "bag export --foxglove")
    from somv2v.view.publisher import ViewPublisher, message_problem

    from .bag import check_output_file, finish_output
    out = check_output_file(output, "--foxglove")
    out.parent.mkdir(parents=True, exist_ok=True)
    # Two passes, each streaming: the first for the vehicles and links the view is set up with, the second
    # writes. The export held every decoded message in a list (about 3x the bag in memory; a 10-minute
    # recording of six LiDARs is ~7 GB), for these three sets.
    vehicles, links, sampled, n = set(), set(), set(), 0
    left_out = LeftOut() if left_out is None else left_out
    for topic, m, _, _ in _messages(bag, left_out, message_problem):
        n += 1
        if type(m).__name__ == "LidarScan":
            vehicles.add(m.vehicle)
        else:
            links.add(m.link)
            if topic.endswith("/scatterers"):
                sampled.add(m.link)
    if not n:
        raise _nothing_left(bag, left_out)
    vehicles, links = sorted(vehicles), sorted(links)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent)
    os.close(fd)
    try:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx)
        view = ViewPublisher(ctx, links or _links_of(vehicles), max_points)
        for topic, m, t_pub, t_log in _messages(bag, LeftOut(), message_problem):   # counted in the first pass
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
        view.flush(t_pub)   # the last frame, had a vehicle missed it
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


def export_ros2(bag, output, storage: str = "mcap", left_out: LeftOut | None = None) -> dict:
    """Messages written per topic; what was left out is counted by reason into `left_out`."""
    from somv2v.io.ros2_export import ros2_problem, write_ros2
    out = Path(output)
    if out.exists():
        raise LogFormatError(f"{out}: exists (a ROS 2 bag is a new directory; remove it first)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        inner = tmpdir / out.name
        left_out = LeftOut() if left_out is None else left_out
        counts = write_ros2(inner, ((t, m, tp) for t, m, tp, _ in _messages(bag, left_out, ros2_problem)), storage)
        if not counts:
            raise _nothing_left(bag, left_out)
        # rosbag2 names its storage file after the directory: keep that name when moving it into place
        os.replace(inner, out)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return counts
