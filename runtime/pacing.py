"""Pacing for the source nodes (lidar_sim, replay): when to start the work for a frame, and waiting
for a time while the node keeps serving its sockets.

A source does its work for a frame (a simulated sweep, a bag read) ``lead`` seconds before the frame
is due, not right after publishing the one before: that is when scar and channel work on it (issue 13).
"""
from __future__ import annotations

import time

from somv2v.errors import SomError

from .params import get


def lead_param(params: dict, node: str) -> float:
    """The node's ``lead_ms`` parameter (0 = auto), refused with one line if negative or NaN."""
    lead_ms = get(params, "lead_ms", 0.0, float, node)
    if not lead_ms >= 0:
        raise SomError(f"{node}: lead_ms {lead_ms} must be >= 0 (0: auto)")
    return lead_ms


def lead_s(recent_s, cap_s: float, lead_ms: float = 0.0) -> float:
    """Seconds before a frame's due time at which its work starts: ``lead_ms`` if given, else twice the
    slowest recent run of that work + 10 ms (work slowed by the pipeline still ends in time), or, with
    none to go by, ``cap_s`` (at once); never more than ``cap_s``."""
    if lead_ms > 0:
        return min(lead_ms / 1e3, cap_s)
    if not recent_s:
        return cap_s
    return min(cap_s, 2.0 * max(recent_s) + 0.010)


def spin_until(node, t: float, should_stop) -> None:
    """Serve the node (heartbeats, subscriptions) until the monotonic time t or a stop, looking at the
    stop at least every 0.1 s."""
    while not should_stop():
        left = t - time.monotonic()
        if left <= 0:
            return
        node.spin_once(min(left, 0.1))
