"""monitor node: a live per-link summary of the ChannelStates, printed every `period_s` seconds.

Parameters: links (all = the scenario's), period_s (1.0), scenario (null), nice (5).
A display, not part of the pipeline: it runs at a lower CPU priority (``nice``, 0 = unchanged) so
that its wake-ups for every ChannelState do not take a core from scar or channel (issue 13).
Per link: rate, distance, K-factor, RMS delay spread, Doppler spread, path gain, number of
paths and end-to-end latency (p50 / max over the period). A ChannelState for another link than its
topic's, or not finite (``input_guard.check_channel_state``, as the channel node checks before it
publishes), is counted as rejected and not shown (review, eighteenth session: a hostile publisher's
NaN filled a link's row, and another link's states counted in its rate).
"""
from __future__ import annotations

import sys
import time

from runtime.introspect import latency_ms
from runtime.params import apply_nice, check_known, get, params_checked
from runtime.transport import Node
from somv2v.input_guard import check_channel_state

KNOWN = {"links", "period_s", "scenario", "nice"}


def format_rows(rows: dict, period_s: float) -> str:
    head = (f"{'link':<10} {'Hz':>5} {'dist m':>7} {'K dB':>6} {'DS ns':>7} {'Dop Hz':>7} {'PG dB':>7} "
            f"{'paths':>5} {'lat p50/max ms':>15}")
    lines = [head]
    for link, r in rows.items():
        if not r["lat"]:
            lines.append(f"{link:<10} {0.0:>5.1f}   (no data)")
            continue
        s, lat = r["last"].summary, sorted(r["lat"])
        lines.append(f"{link:<10} {len(lat) / period_s:>5.1f} {s['distance_m']:>7.1f} {s['k_factor_db']:>6.1f} "
                     f"{s['rms_delay_spread_s'] * 1e9:>7.1f} {s['doppler_spread_hz']:>7.1f} {s['path_gain_db']:>7.1f} "
                     f"{r['last'].delay_s.size:>5d} {lat[len(lat) // 2]:>7.1f}/{lat[-1]:<7.1f}")
    return "\n".join(lines)


def shown(link: str, m) -> bool:
    """Is ChannelState ``m``, received on ``link``'s topic, one for the table: that link's, and finite?"""
    return m.link == link and not check_channel_state(m.delay_s, m.gain, m.doppler_hz, m.summary)


def main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    apply_nice(params, 5, name)
    from somv2v.world.scenario import load_scenario

    from .scar import select_links
    # the scenario's links, checked as scar and channel check them: `links: bogus` was five rows of one letter
    # each, and unknown links rows that never got data (a launch review)
    links = [l[0] for l in select_links(load_scenario(get(params, "scenario", None, str, name)),
                                        get(params, "links", "all", (str, list), name))]
    period = get(params, "period_s", 1.0, float, name, above=0, hi=3600)
    params_checked()
    node = Node(name, remaps)
    node.counters.setdefault("rejected", 0)
    rows = {l: {"last": None, "lat": []} for l in links}
    by_topic = {node.subscribe(f"/links/{l}/channel", "ChannelState"): l for l in links}
    try:
        next_print = time.monotonic() + period
        while not should_stop():
            for topic, m, recv_ns in node.poll(max(0.0, next_print - time.monotonic())):
                link = by_topic[topic]
                if not shown(link, m):
                    node.count("rejected")
                    continue
                r = rows[link]
                r["last"] = m
                r["lat"].append(latency_ms(m, recv_ns))
            if time.monotonic() >= next_print:
                sys.stdout.write(format_rows(rows, period) + "\n\n")
                sys.stdout.flush()
                for r in rows.values():
                    r["lat"] = []
                next_print += period
    finally:
        node.close()
