"""Watch the 18 links from outside: arrival times of every ChannelState, NaN checks, recovery after a fault.

Used by the fault-injection test (tests/test_faults.py) and the soak benchmark (benchmarks/soak.py).
A LinkWatcher subscribes to /links/<link>/channel in a thread of its own and keeps, per link,
(receive time on the monotonic clock, stamp, end-to-end latency). `recovery` says when, after
an event, every link was back at its rate for a whole second, and how many frames it lost.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .client import Subscriber, channel_topics
from .introspect import latency_ms


def nan_fields(state) -> list[str]:
    """The fields of a ChannelState that hold NaN (or an inf where no inf is documented: only k_factor_db
    may be -inf / +inf)."""
    bad = [n for n in ("delay_s", "gain", "doppler_hz") if not np.isfinite(getattr(state, n)).all()]
    bad += [f"summary.{k}" for k, v in state.summary.items() if math.isnan(v) or (math.isinf(v) and k != "k_factor_db")]
    bad += [f"timings_ms.{k}" for k, v in state.timings_ms.items() if not math.isfinite(v)]
    return bad


@dataclass
class Recovery:
    event: str
    t_event: float
    recovered_s: float | None          # event -> every link steady again (None: not within the horizon)
    per_link_s: dict = field(default_factory=dict)
    lost: dict = field(default_factory=dict)   # link -> frames missing in the gap
    max_gap_s: float = 0.0

    @property
    def frames_lost(self) -> int:
        return sum(self.lost.values())


def lost_frames(arrivals, t0, t1, period_ns=100_000_000) -> int:
    """Frames the simulator stamped but the link did not deliver: holes in the stamps received in [t0, t1).
    (A simulator slower than 10 Hz on a busy machine stamps fewer frames; that is a low rate, not a loss.)"""
    stamps = sorted({a[1] for a in arrivals if t0 <= a[0] < t1})
    return sum(max(0, round((b - a) / period_ns) - 1) for a, b in zip(stamps, stamps[1:]))


class LinkWatcher:
    def __init__(self, links, master_uri=None, period_s: float = 0.1):
        self.links = list(links)
        self.period = period_s
        self.slack = 0.9   # "steady": at least this share of the nominal rate over a whole second
        self.arrivals: dict[str, list] = {l: [] for l in self.links}   # link -> [(t_mono, stamp_ns, latency_ms)]
        self.nan: list = []          # (link, stamp, fields)
        self.received = 0
        self._uri = master_uri
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)

    def _run(self):
        with Subscriber(channel_topics(self.links), "ChannelState", master_uri=self._uri) as sub:
            while not self._stop.is_set():
                r = sub.recv(0.1)
                if r is None:
                    continue
                _, m, recv_ns = r
                t = time.monotonic()
                bad = nan_fields(m)
                with self._lock:
                    self.received += 1
                    if bad:
                        self.nan.append((m.link, m.header.stamp_ns, bad))
                    if m.link in self.arrivals:
                        self.arrivals[m.link].append((t, m.header.stamp_ns, latency_ms(m, recv_ns)))

    def times(self, link) -> list:
        with self._lock:
            return [a[0] for a in self.arrivals[link]]

    def steady_from(self, link, t0: float, window_s: float = 1.0):
        """First arrival at or after t0 that starts a whole window_s with >= slack * rate arrivals; None if none."""
        ts = self.times(link)
        need = int(self.slack * window_s / self.period)
        i = next((k for k, t in enumerate(ts) if t >= t0), None)
        if i is None:
            return None
        for k in range(i, len(ts)):
            end = ts[k] + window_s
            if ts[-1] < end:
                return None          # not yet a whole window after it
            n = sum(1 for t in ts[k:] if t < end)
            if n >= need:
                return ts[k]
        return None

    def wait_steady(self, t0: float, timeout_s: float, links=None) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if all(self.steady_from(l, t0) is not None for l in (links or self.links)):
                return True
            time.sleep(0.2)
        return False

    def recovery(self, event: str, t_event: float, horizon_s: float = 10.0) -> Recovery:
        """After t_event: when was every link steady again, and how many frames did each lose on the way."""
        rec = Recovery(event, t_event, None)
        worst = 0.0
        for l in self.links:
            s = self.steady_from(l, t_event)
            if s is None or s - t_event > horizon_s:
                return rec
            rec.per_link_s[l] = s - t_event
            worst = max(worst, s - t_event)
            ts = self.times(l)
            before = [t for t in ts if t < t_event]
            seq = ([before[-1]] if before else [t_event]) + [t for t in ts if t_event <= t <= s]
            gaps = [b - a for a, b in zip(seq, seq[1:])]
            rec.lost[l] = sum(max(0, round(g / self.period) - 1) for g in gaps)
            rec.max_gap_s = max([rec.max_gap_s] + gaps)
        rec.recovered_s = worst
        return rec

    def rates(self, t0: float, t1: float) -> dict:
        return {l: sum(1 for t in self.times(l) if t0 <= t < t1) / (t1 - t0) for l in self.links}

    def latencies(self, t0: float, t1: float) -> list:
        with self._lock:
            return [a[2] for l in self.links for a in self.arrivals[l] if t0 <= a[0] < t1]
