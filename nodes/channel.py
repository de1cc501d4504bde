"""channel node: ScattererMap (/links/<link>/density) -> ChannelState (/links/<link>/channel)
and the sampled scatterers (/links/<link>/scatterers, a ScattererMap with class and cluster).

One stateful somv2v.channel.api.LinkChannel per link (time-consistent scatterers).
Parameters: vtd (high: which fitted channel parameters), params_file (null = shipped),
consistent (true), seed (0), links (all = whatever arrives; or a list), scatterers (true:
also publish the sampled scatterers).
All density maps that arrived are processed in one go, newest frame per link only (a
link that falls behind skips frames instead of queueing them; counted as dropped).
"""
from __future__ import annotations

import logging
import time
import zlib

import numpy as np

import msgs

from runtime.params import check_known, get
from runtime.transport import Node

log = logging.getLogger("channel")
KNOWN = {"vtd", "params_file", "consistent", "seed", "links", "scatterers", "scenario"}


class ChannelBank:
    """Pure: one LinkChannel per link; ScattererMap -> (ChannelState, sampled ScattererMap)."""

    def __init__(self, params, seed=0, consistent=True):
        self.params, self.seed, self.consistent = params, seed, consistent
        self.links = {}

    def _link(self, name, tx="", rx=""):
        from somv2v.channel.api import LinkChannel, pair_seed
        ch = self.links.get(name)
        if ch is None:
            # a seed per unordered pair (A->B and B->A share their draws), independent of arrival order
            seed = pair_seed(self.seed, tx, rx) if tx and rx else self.seed + zlib.crc32(name.encode()) % 100_000
            ch = self.links[name] = LinkChannel(self.params, seed=seed, consistent=self.consistent)
        return ch

    def update(self, m: msgs.ScattererMap):
        t0 = time.perf_counter()
        ch = self._link(m.link, m.tx, m.rx)
        t_s = m.header.stamp_ns / 1e9
        if ch._t is not None and t_s < ch._t:  # the source looped or restarted: start the link afresh
            ch.reset()
        r = ch.update(t_s, m.density, m.box, m.features, m.tx_pose[:3], m.rx_pose[:3], m.tx_velocity, m.rx_velocity)
        dt = (time.perf_counter() - t0) * 1e3
        timings = dict(m.timings_ms)
        timings["channel.model"] = dt
        summary = {k: float(r.summary.get(k, np.nan)) for k in msgs.SUMMARY_KEYS}
        state = msgs.ChannelState(msgs.Header(m.header.stamp_ns, m.header.seq, "world", 0), m.link, m.tx, m.rx,
                                  r.delay_s, r.gain, r.doppler_hz, r.kind, summary, list(m.sources), timings)
        scat = msgs.ScattererMap(msgs.Header(m.header.stamp_ns, m.header.seq, "world", 0), m.link, m.tx, m.rx,
                                 m.density, m.box, m.features, m.n_valid, m.tx_pose, m.rx_pose, m.tx_velocity,
                                 m.rx_velocity, r.scatterers, r.scatterer_class, r.scatterer_cluster,
                                 list(m.sources), timings)
        return state, scat


def warm_up(cparams) -> None:
    """One throwaway update before data arrives: the first call pays imports and first-use setup."""
    from msgs import examples
    bank = ChannelBank(cparams)
    for seq in range(2):
        m = examples.scatterer_map("WarmA-WarmB", seq=seq)
        m.tx_pose[:], m.rx_pose[:] = [-20.0, 0.0, 1.8, 0.0], [20.0, 0.0, 1.8, 0.0]
        bank.update(m)


def main(params, remaps, name, should_stop):
    from somv2v.channel.api import ChannelParams
    check_known(params, KNOWN, name)
    cparams = ChannelParams.load(get(params, "vtd", "high", str, name), get(params, "params_file", None, str, name))
    bank = ChannelBank(cparams, get(params, "seed", 0, int, name), get(params, "consistent", True, bool, name))
    links = get(params, "links", "all", (str, list), name)
    if links == "all":
        from somv2v.world.scenario import load_scenario
        links = [ln.name for ln in load_scenario(get(params, "scenario", None, str, name)).links]
    publish_scatterers = get(params, "scatterers", True, bool, name)
    node = Node(name, remaps)
    out = {}
    for link in links:
        node.subscribe(f"/links/{link}/density", "ScattererMap", latest=True)
        out[link] = (node.advertise(f"/links/{link}/channel", "ChannelState"),
                     node.advertise(f"/links/{link}/scatterers", "ScattererMap") if publish_scatterers else None)
    warm_up(cparams)
    log.info("%d links, channel parameters %s", len(links), "fitted" if getattr(cparams, "fitted", False) else "default")
    try:
        while not should_stop():
            for topic, m, recv_ns in node.poll(0.1):
                start_ns = time.time_ns()
                state, scat = bank.update(m)
                state.timings_ms["channel.wait"] = (start_ns - m.header.pub_time_ns) / 1e6  # transport + queue
                pub_state, pub_scat = out[m.link]
                pub_state.publish(state)
                if pub_scat is not None:
                    pub_scat.publish(scat)
    finally:
        node.close()
