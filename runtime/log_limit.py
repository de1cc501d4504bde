"""How often a node logs a counted, skipped input: the first few, every Nth after, and the first of each kind.

A plain "first 3, then every 100th" hid most reasons: a client sending six kinds of bad message saw three of the
first kind logged and then one line per hundred, whatever its kind (a client probe, 22nd session). A reason's kind
is its text with numbers and quoted values blanked, so "dtype '=f4'" and "dtype '>f4'" are one kind and
"12 non-finite point(s)" and "3 non-finite point(s)" another.
"""
from __future__ import annotations

import re

# a quoted value has no space in it: an apostrophe in "scan's stamp isn't" is not a quote (review, 22nd session)
_VALUES = re.compile(r"'[^'\s]{0,200}'|\"[^\"\s]{0,200}\"|[-+]?\d[\d.,e+-]*")
MAX_KINDS = 64     # a hostile sender cannot grow the set without bound: past this, only the count rule logs


def reason_kind(why: str) -> str:
    return _VALUES.sub("#", why)[:120]


class ReasonLog:
    """should_log(n, why): log the n-th skipped input (1-based) if n <= first, n % every == 0, or its kind is new."""

    def __init__(self, first: int = 3, every: int = 100):
        self.first, self.every, self.kinds = first, every, set()

    def should_log(self, n: int, why: str) -> bool:
        kind = reason_kind(why)
        new = kind not in self.kinds and len(self.kinds) < MAX_KINDS
        if new:
            self.kinds.add(kind)
        return new or n <= self.first or n % self.every == 0


class StaleRun:
    """A run of stale inputs (queued too long: somv2v.input_guard's STALE), counted as `stale` and `rejected` and
    said in one line when the run ends: how many were dropped and the oldest's age. Logged per input, an episode
    took four or five lines, and a second stop of the same node said nothing new (a restart probe and its re-probe,
    23rd session)."""

    def __init__(self, log, what: str):
        self.log, self.what, self.n, self.oldest_s = log, what, 0, 0.0

    def stale(self, queued_s: float, counters: dict) -> None:
        counters["stale"] = counters.get("stale", 0) + 1
        counters["rejected"] = counters.get("rejected", 0) + 1
        self.n += 1
        self.oldest_s = max(self.oldest_s, queued_s)

    def fresh(self) -> None:
        if self.n:
            from somv2v.input_guard import StampGuard
            # a queue time is reported up to the cap: an hour's clock offset read "3600.0 s" (a client review)
            age = f"{self.oldest_s:.1f} s" if self.oldest_s < StampGuard.STALE_CAP_S else \
                f"{StampGuard.STALE_CAP_S:.0f} s or more"
            self.log.warning("dropped %d stale %s (the oldest sent %s before it was read: this node was stopped "
                             "or starved, or its source's clock is behind); going on with the newest", self.n,
                             self.what, age)
            self.n, self.oldest_s = 0, 0.0
