"""channel node: ScattererMap (/links/<link>/density) -> ChannelState (/links/<link>/channel)
and the sampled scatterers (/links/<link>/scatterers, a ScattererMap with class and cluster).

One stateful somv2v.channel.api.LinkChannel per link (time-consistent scatterers); the links whose
maps arrived together are updated in one batched call (somv2v.channel.batch, the same results).
Parameters: vtd (high: which fitted channel parameters), params_file (null = shipped),
consistent (true), seed (0), links (all = whatever arrives; or a list), scatterers (true:
also publish the sampled scatterers).
All density maps that arrived are processed in one go, newest frame per link only (a
link that falls behind skips frames instead of queueing them; counted as dropped).
gather_ms (2.0; 0 = off, else 1-100): after a poll, the maps of the newest frame still missing are waited for
(those of the links that came with the first maps of one of the last two frames: ExpectedLinks), through 3
gather_ms of silence, at most 10 gather_ms in all: scar publishes a frame's maps back to back, and one batched
update of all of them ends sooner than two or three of its parts. The states are published before the
sampled scatterers.
max_ahead_s (1.0): a map stamped further ahead of the other links' maps is rejected.
track_speed_mps (null = the fitted v_track_max_mps, 4.5 m/s on the crossroad's slow Table I traffic; 0.5-100):
the LiDAR blob tracker's top speed (its gate, and the most a tracked velocity may be). Dynamic scatterers on
objects faster than it are not tracked and take v_dyn_default (0 m/s): a world of faster traffic wants a
higher one (a channel review, 31st session: at 20 m/s no blob was tracked).
A map with an implausible stamp or content (non-finite, out of range, link not matching
its topic) is rejected (counted per node, `somv2v topic list`); a confirmed jump back in
time resets every link. A ChannelState that is not finite is never published.
"""
from __future__ import annotations

import collections
import logging
import time
import zlib

import numpy as np

import msgs

from runtime.log_limit import ReasonLog, StaleRun
from runtime.params import check_known, check_only, get, params_checked
from runtime.transport import Node

log = logging.getLogger("channel")
KNOWN = {"vtd", "params_file", "consistent", "seed", "links", "scatterers", "scenario", "max_ahead_s", "gather_ms",
         "track_speed_mps"}


class ChannelBank:
    """Pure: one LinkChannel per link; ScattererMap -> (ChannelState, sampled ScattererMap)."""

    def __init__(self, params, seed=0, consistent=True):
        self.params, self.seed, self.consistent = params, seed, consistent
        self.links = {}
        self.frames: dict[str, object] = {}   # link -> the frame of its last map (its yaw, or an unknown frame's name)
        self.frame_changes = 0

    def _link(self, name, tx="", rx=""):
        from somv2v.channel.api import LinkChannel, pair_seed
        ch = self.links.get(name)
        if ch is None:
            # a seed per unordered pair (A->B and B->A share their draws), independent of arrival order
            seed = pair_seed(self.seed, tx, rx) if tx and rx else self.seed + zlib.crc32(name.encode()) % 100_000
            ch = self.links[name] = LinkChannel(self.params, seed=seed, consistent=self.consistent)
        return ch

    def _open(self, m: msgs.ScattererMap):
        """The link's model, started afresh where its source looped or restarted (time went back) or where its maps
        come in another frame than before (scar turned its grid to the streets, msgs/frames.py: the link's
        time-consistent scatterers and tracked blobs are in the old frame)."""
        from msgs.frames import frame_yaw_deg
        ch = self._link(m.link, m.tx, m.rx)
        t_s = m.header.stamp_ns / 1e9
        # the frame as a yaw where it names one ("world" and "world_yaw/-0.000" are one frame: a review), else its name
        yaw = frame_yaw_deg(m.header.frame_id)
        frame = m.header.frame_id if yaw is None else yaw + 0.0
        moved = self.frames.get(m.link, frame) != frame
        if ch._t is not None and (t_s < ch._t or moved):
            if moved:
                self.frame_changes += 1
                # a producer flipping frames gets a line now and then, not one a map
                if self.frame_changes <= 3 or self.frame_changes % 100 == 0:
                    log.info("%s: maps now in frame %s: link started afresh (frame change #%d)", m.link,
                             m.header.frame_id, self.frame_changes)
            ch.reset()
        self.frames[m.link] = frame
        return ch

    def reset(self) -> None:
        for ch in self.links.values():
            ch.reset()

    def update(self, m: msgs.ScattererMap):
        """(ChannelState, sampled ScattererMap) of one map, by the per-link model (update_many gives the
        same); a bad input raises ChannelInputError."""
        t0 = time.perf_counter()
        ch = self._open(m)
        r = ch.update(m.header.stamp_ns / 1e9, m.density, m.box, m.features, m.tx_pose[:3], m.rx_pose[:3],
                      m.tx_velocity, m.rx_velocity)
        return self._messages(m, r, (time.perf_counter() - t0) * 1e3, 1)

    def update_many(self, maps: list) -> list:
        """Per map, in order: (ChannelState, sampled ScattererMap), or the ChannelInputError its input
        raised (that link is reset; the other links go on). All links in one batched update; a link with
        several maps gets them in successive rounds. channel.model is the batch's time (every link of the
        batch waits for it)."""
        from somv2v.channel.batch import update_links
        from somv2v.channel.errors import ChannelInputError
        out = [None] * len(maps)
        pending = list(range(len(maps)))
        while pending:
            seen, now, later = set(), [], []
            for i in pending:
                (later if maps[i].link in seen else now).append(i)
                seen.add(maps[i].link)
            t0 = time.perf_counter()
            items = []
            for i in now:
                m = maps[i]
                ch = self._open(m)
                t_s = m.header.stamp_ns / 1e9
                items.append((ch, (t_s, m.density, m.box, m.features, m.tx_pose[:3], m.rx_pose[:3], m.tx_velocity,
                                   m.rx_velocity)))
            results = update_links(items)
            dt = (time.perf_counter() - t0) * 1e3
            for i, (ch, _), r in zip(now, items, results):
                if isinstance(r, ChannelInputError):
                    ch.reset()   # e.g. a link whose own time went back within the guard's window
                    out[i] = r
                else:
                    out[i] = self._messages(maps[i], r, dt, len(now))
            pending = later
        return out

    @staticmethod
    def _messages(m: msgs.ScattererMap, r, dt_ms: float, batch: int):
        timings = dict(m.timings_ms)
        timings["channel.model"] = dt_ms
        timings["channel.batch_size"] = float(batch)   # links in this update: maps split over polls show here
        summary = {k: float(r.summary.get(k, np.nan)) for k in msgs.SUMMARY_KEYS}
        state = msgs.ChannelState(msgs.Header(m.header.stamp_ns, m.header.seq, "world", 0), m.link, m.tx, m.rx,
                                  r.delay_s, r.gain, r.doppler_hz, r.kind, summary, list(m.sources), timings)
        # the sampled scatterers are in the map's own frame (the world's, or the street-aligned one scar chose)
        scat = msgs.ScattererMap(msgs.Header(m.header.stamp_ns, m.header.seq, m.header.frame_id, 0), m.link, m.tx,
                                 m.rx, m.density, m.box, m.features, m.n_valid, m.tx_pose, m.rx_pose, m.tx_velocity,
                                 m.rx_velocity, r.scatterers, r.scatterer_class, r.scatterer_cluster,
                                 list(m.sources), timings)
        return state, scat


def map_problem(m) -> str | None:
    """Why channel refuses a ScattererMap's content (non-finite or out-of-range maps and poses, too many
    scatterers, sources that are not its link's scans, bad timings), or None. MapGate's and runtime.offline's."""
    from somv2v.input_guard import check_density_map, check_provenance
    return check_density_map(m.density, m.box, m.features, m.tx_pose, m.rx_pose, m.tx_velocity, m.rx_velocity,
                             m.n_valid) or check_provenance(m.tx, m.rx, m.sources, m.timings_ms)


def state_problem(state) -> str | None:
    """Why a ChannelState may not be published (not finite), or None. MapGate's and runtime.offline's."""
    from somv2v.input_guard import check_channel_state
    return check_channel_state(state.delay_s, state.gain, state.doppler_hz, state.summary, state.timings_ms)


class MapGate:
    """Pure: the node boundary of channel. ScattererMap -> (ChannelState, ScattererMap) or None (rejected,
    counted). Implausible stamps and contents are rejected; a confirmed jump back resets every link; an
    output that is not finite is withheld."""

    def __init__(self, bank: ChannelBank, counters: dict, guard=None, log_every: int = 100):
        from somv2v.input_guard import StampGuard
        self.bank, self.counters, self.log_every = bank, counters, log_every
        self.reasons = ReasonLog(3, log_every)
        self.stale_run = StaleRun(log, "maps")
        self.guard = guard or StampGuard()
        # link -> (stamp s, tx pose, tx velocity, rx pose, rx velocity, frame id) of its last map
        self.last_ends: dict = {}
        for k in ("rejected", "time_jumps", "pose_jumps"):
            self.counters.setdefault(k, 0)

    def _moved_too_far(self, topic, m) -> bool:
        """True when the link's Tx or Rx moved farther since its last map than their speeds allow (a
        relocalisation): the link then starts afresh, as its time-consistent scatterers belong to the old
        pose (review, nineteenth session: a 1 km pose jump went on as a 900 m link with the 100 m link's
        scatterers). Counted and logged; the map is used (the new pose may be the corrected one)."""
        from somv2v.input_guard import implausible_motion
        t = m.header.stamp_ns / 1e9
        last = self.last_ends.get(m.link)
        self.last_ends[m.link] = (t, m.tx_pose, m.tx_velocity, m.rx_pose, m.rx_velocity, m.header.frame_id)
        if last is not None and last[5] != m.header.frame_id:
            return False   # poses in another frame are not a jump (ChannelBank starts the link afresh)
        if last is None or t <= last[0]:
            return False
        for end, p0, v0, p1, v1 in (("tx", last[1], last[2], m.tx_pose, m.tx_velocity),
                                    ("rx", last[3], last[4], m.rx_pose, m.rx_velocity)):
            d = implausible_motion(p0, v0, last[0], p1, v1, t)
            if d is not None:
                n = self.counters["pose_jumps"] = self.counters["pose_jumps"] + 1
                if n <= 3 or n % self.log_every == 0:
                    log.warning("%s: %s (%s) moved %.1f m in %.2f s, more than its speed allows: pose jump #%d, "
                                "link reset", topic, end, m.tx if end == "tx" else m.rx, d, t - last[0], n)
                return True
        return False

    def _reject(self, topic, why) -> None:
        n = self.counters["rejected"] = self.counters["rejected"] + 1
        if self.reasons.should_log(n, why):   # the first of each kind of reason too
            log.warning("%s: rejected map #%d: %s", topic, n, why)

    def process(self, topic: str, m: msgs.ScattererMap) -> list:
        """[(ChannelState, sampled ScattererMap)] for this map (and maps held back that a time jump confirmed)."""
        return self.process_many([(topic, m)])

    def process_many(self, items: list) -> list:
        """process() for [(topic, map)] that arrived together, in order: the accepted maps are updated
        in one batch (a time jump first updates the maps before it, then resets every link)."""
        from somv2v.input_guard import JUMP, REJECT, STALE
        out, todo = [], []
        for topic, m in items:
            if topic != f"/links/{m.link}/density" or m.link != f"{m.tx}-{m.rx}":
                self._reject(topic, f"map of link {m.link!r} ({m.tx} -> {m.rx}) on {topic}")
                continue
            bad = map_problem(m)
            if bad:
                self._reject(topic, bad)
                continue
            # when its data entered the graph: its scans' earliest publication (a map that a stalled scar node
            # published late is as old as its scans)
            sent = min((s.pub_time_ns for s in m.sources), default=m.header.pub_time_ns)
            # stale or not by this hop alone (the map's own publication): a frame scar was slow on is not stale
            v = self.guard.check(m.link, m.header.stamp_ns, m, sent, hop_ns=m.header.pub_time_ns)
            if v.action == REJECT:
                if v.reason.startswith(STALE):   # said once for the episode, by stale_run (not a line each)
                    self.stale_run.stale(v.queued_s, self.counters)
                    continue
                self._reject(topic, f"stamp {m.header.stamp_ns / 1e9:.3f} s: {v.reason}")
                continue
            self.stale_run.fresh()
            if v.action == JUMP:
                out += self._run(todo)
                todo = []
                self.counters["time_jumps"] += 1
                log.warning("time jumped %s by %.3f s (%s), resetting", "back" if v.jump_ns < 0 else "ahead",
                            abs(v.jump_ns) / 1e9, v.reason)
                self.bank.reset()
                self.last_ends.clear()
                todo = [(topic, mm) for mm in v.replay]
            if self._moved_too_far(topic, m):
                if any(mm.link == m.link for _, mm in todo):
                    out += self._run(todo)   # this link's earlier map of the batch first: the reset falls between
                    todo = []
                ch = self.bank.links.get(m.link)
                if ch is not None:
                    ch.reset()
            todo.append((topic, m))
        out += self._run(todo)
        if self.bank.frame_changes:   # links started afresh in a new street frame (`somv2v topic list`)
            self.counters["frame_changes"] = self.bank.frame_changes
        return out

    def _run(self, todo: list) -> list:
        out = []
        if not todo:
            return out
        for (topic, _), r in zip(todo, self.bank.update_many([m for _, m in todo])):
            if isinstance(r, Exception):   # a ChannelInputError: that link was reset, the others went on
                self._reject(topic, str(r))
                continue
            state, scat = r
            bad = state_problem(state)
            if bad:
                self.counters["withheld"] = self.counters.get("withheld", 0) + 1
                self._reject(topic, f"output withheld: {bad}")
                continue
            out.append((state, scat))
        return out


GATHER_MAX_POLLS = 10   # a gather lasts at most this many gather_ms
# a frame still missing a link that came in the frame before is waited for through this many gather_ms of silence
# (issue 13: on two cores the scar node is preempted while it publishes, by the channel worker that already has
# its maps; a gap of 2-5 ms then split the other worker's frame in two, and the second part waited for the first
# part's update: 4-6 ms more at the tail of a bench run)
GATHER_SILENCE_POLLS = 3


def gather_frame(items: list, poll, missing, gather_s: float) -> list:
    """items ([(topic, map, recv_ns)] of one poll) and what poll(timeout) brings while the newest frame still
    lacks links (``missing(newest stamp, links of it here)``: a set, ``ExpectedLinks.missing``), for at most
    GATHER_MAX_POLLS gather_s in all; the gather ends once GATHER_SILENCE_POLLS gather_s pass without a map.
    Nothing is dropped: a link whose map never comes costs that wait, and an older or newer map that arrives
    meanwhile is kept (the batch gives a link with several maps each in turn)."""
    items = list(items)
    # a deadline too: maps of frame after frame coming less than gather_s apart (a backlog, scar workers
    # out of phase) while one link never completes must not hold the maps already here
    end = time.monotonic() + GATHER_MAX_POLLS * gather_s
    silent_since = time.monotonic()
    while gather_s > 0 and items and time.monotonic() < end:
        newest = max(m.header.stamp_ns for _, m, _ in items)
        if not missing(newest, {m.link for _, m, _ in items if m.header.stamp_ns == newest}):
            break
        more = poll(gather_s)
        if more:
            items += more
            silent_since = time.monotonic()
        elif time.monotonic() - silent_since >= GATHER_SILENCE_POLLS * gather_s * 0.999:
            break
    return items


class ExpectedLinks:
    """Pure: which of its links a channel worker waits for in a gather (``gather_frame``).

    A frame's first gather waits for the links that came in the first gather of one of the last two frames:
    a frame split once by a gap (a preempted publisher) is waited for whole again in the next frame, a link
    that stopped coming is waited for twice, and links that come in a later part every frame (two scar workers
    out of phase) are not waited for there. A later gather of the same frame waits for the links of the last
    two frames that have not come in it yet. Only the worker's own links count: a map the gate will reject
    (a link it does not serve) changes nothing."""

    JUMP_NS = 1_000_000_000   # a map this far behind the newest frame starts the frame bookkeeping afresh

    def __init__(self, links):
        from collections import deque
        self.own = set(links)
        self.first_parts = deque([set(self.own)], maxlen=2)   # the links of each recent frame's first gather
        self.wholes = deque([set(self.own)], maxlen=2)        # the links of each recent frame, all its gathers
        self.frame, self.frame_links = None, set()            # the newest frame so far and its links

    def _older(self, stamp: int) -> bool:
        """A late map of a frame before the newest one (not a jump back: that is more than JUMP_NS back)."""
        return self.frame is not None and self.frame - self.JUMP_NS <= stamp < self.frame

    def missing(self, newest: int, have: set) -> set:
        if newest == self.frame:   # a later part of a frame already begun
            return set().union(*self.wholes) - self.frame_links - have
        if self._older(newest):    # late maps alone: their frame was updated already
            return set()
        return set().union(*self.first_parts) - have

    def saw(self, items) -> None:
        mine = [m for _, m, _ in items if m.link in self.own]
        if not mine:
            return
        newest = max(m.header.stamp_ns for m in mine)
        links = {m.link for m in mine if m.header.stamp_ns == newest}
        if newest == self.frame:
            self.frame_links |= links
            return
        if self._older(newest):
            return
        if self.frame is not None:   # a new frame (or a jump back in time) closes the one before
            self.wholes.append(self.frame_links)
        self.first_parts.append(links)
        self.frame, self.frame_links = newest, set(links)


def warm_up(cparams) -> None:
    """Throwaway updates before data arrives, on the node's path (a batch of two links): the first call
    pays imports and first-use setup."""
    from msgs import examples
    bank = ChannelBank(cparams)
    for seq in range(2):
        maps = []
        for link, tx, rx in (("WarmA-WarmB", -20.0, 20.0), ("WarmB-WarmA", 20.0, -20.0)):
            m = examples.scatterer_map(link, seq=seq)
            m.tx_pose[:], m.rx_pose[:] = [tx, 0.0, 1.8, 0.0], [rx, 0.0, 1.8, 0.0]
            # the example's density is sparse, a few scatterers a link as ScaR predicts (a dense one made the
            # warm-up's clustering cost 0.7 s, which a respawned node paid before its first frame)
            maps.append(m)
        bank.update_many(maps)


def publish_frame(done: list, out: dict, sent: dict, start_ns: int, done_ns: int, recent_ms, counters: dict,
                  clock_ns=time.time_ns) -> int:
    """Publish a frame's [(ChannelState, ScattererMap)]: every state, then the scatterer maps (``out``: link ->
    (state publisher, scatterer publisher or None)). ``sent``: (link, stamp) -> when its map was published (None: the
    fallback), for channel.wait. Returns the states published.

    Once the frame's work since ``start_ns`` has taken far longer than the recent frames' (``recent_ms``, by scar's
    ``stalled_in_frame``), the node was stopped (SIGSTOP) or starved in it: the rest is not published, and
    ``stale_frames`` counts it. A fault review (30th session): a channel worker resumed after a 3.5 s stop published
    a whole frame 3.6 s old as live; the stale-map rule (StampGuard) runs before the model, not after it."""
    from .scar import stalled_in_frame

    def stopped() -> bool:
        work_ms = (clock_ns() - start_ns) / 1e6
        if not stalled_in_frame(work_ms, recent_ms):
            return False
        counters["stale_frames"] = counters.get("stale_frames", 0) + 1
        log.warning("the frame at %.3f s took %.1f s (this node was stopped or starved): the rest of it is not "
                    "published", done[0][0].header.stamp_ns / 1e9, work_ms / 1e3)
        return True
    n = 0
    for state, _ in done:
        if stopped():
            return n
        # transport + queue (a map a time jump held back: since the last map's publication)
        state.timings_ms["channel.wait"] = (start_ns - sent.get((state.link, state.header.stamp_ns), sent[None])) / 1e6
        # from the batch's end to this state's publication: the states published before it
        state.timings_ms["channel.publish"] = (clock_ns() - done_ns) / 1e6
        out[state.link][0].publish(state, renumber=True)
        n += 1
    # the scatterers after every state: a scatterer map carries the feature maps (~78 kB to encode and send), and
    # the states are what a hardware-in-the-loop subscriber waits for
    for state, scat in done:
        if out[state.link][1] is not None:
            if stopped():
                return n
            out[state.link][1].publish(scat, renumber=True)
    if done:
        recent_ms.append((clock_ns() - start_ns) / 1e6)
    return n


def main(params, remaps, name, should_stop):
    import numpy.random  # noqa: F401  in this thread first: numba imports it too, and two threads importing it at once can deadlock
    # every parameter is checked before the background load starts (see nodes/scar.py's main)
    check_known(params, KNOWN, name)
    vtd = get(params, "vtd", "high", str, name)
    params_file = get(params, "params_file", None, str, name)
    seed = get(params, "seed", 0, int, name)
    consistent = get(params, "consistent", True, bool, name)
    links = get(params, "links", "all", (str, list), name)
    scenario_file = get(params, "scenario", None, str, name)
    publish_scatterers = get(params, "scatterers", True, bool, name)
    gather_ms = get(params, "gather_ms", 2.0, float, name)
    if not (gather_ms == 0 or 1 <= gather_ms <= 100):   # the node's poll waits whole milliseconds
        from runtime.params import ParamError
        raise ParamError(f"{name}: gather_ms {gather_ms} should be 0 (off) or between 1 and 100")
    max_ahead = get(params, "max_ahead_s", 1.0, float, name, above=0, hi=3600)
    track_speed = get(params, "track_speed_mps", None, float, name, lo=0.5, hi=100)
    from somv2v.channel.api import ChannelParams
    from somv2v.world.scenario import load_scenario
    from .scar import node_topic_of, select_links
    # the scenario's links, as scar checks them: "bogus" was taken as five links b, o, g, u, s (a probe, twentieth
    # session), and [] as a node that serves nothing
    links = [ln[0] for ln in select_links(load_scenario(scenario_file), links)]
    if check_only():   # launch --check: the parameter file too; nothing starts in the background
        ChannelParams.load(vtd, params_file)
        params_checked()
    from somv2v.channel import map_kernels
    # then first thing: numba loads the compiled map tests while the node sets up (numpy until they are ready)
    map_kernels.warm_up(background=True)
    cparams = ChannelParams.load(vtd, params_file)
    if track_speed is not None:
        cparams.v_track_max_mps = track_speed
    bank = ChannelBank(cparams, seed, consistent)
    node = Node(name, remaps)
    expected = ExpectedLinks(links)
    from somv2v.input_guard import StampGuard
    gate = MapGate(bank, node.counters, StampGuard(max_ahead_s=max_ahead, max_behind_s=max_ahead))
    out = {}
    for link in links:
        node.subscribe(f"/links/{link}/density", "ScattererMap", latest=True)
        out[link] = (node.advertise(f"/links/{link}/channel", "ChannelState"),
                     node.advertise(f"/links/{link}/scatterers", "ScattererMap") if publish_scatterers else None)
    warm_up(cparams)
    fit = "default"
    if getattr(cparams, "fitted", False):
        # where they come from and how far their distance tables reach (K is held at the last entry beyond):
        # parameters fitted on the crossroad were applied to every layout without a word (a probe, 21st session)
        table = list(getattr(cparams, "dist_table_m", None) or [])
        reach = f", distance tables to {max(table):.0f} m (held beyond)" if table else ""
        fit = f"fitted on {getattr(cparams, 'source', None) or 'an unnamed dataset'}{reach}"
    log.info("%d links, channel parameters %s; blob tracker up to %g m/s%s", len(links), fit,
             cparams.v_track_max_mps, "" if track_speed is not None else " (track_speed_mps sets it)")
    recent_ms = collections.deque(maxlen=50)   # the last frames' work (ms): a frame far over them was a stop
    try:
        while not should_stop():
            items = node.poll(0.1)
            if not items:
                continue
            items = gather_frame(items, node.poll, expected.missing, gather_ms / 1e3)
            expected.saw(items)
            start_ns = time.time_ns()
            sent = {(m.link, m.header.stamp_ns): m.header.pub_time_ns for _, m, _ in items}
            sent[None] = items[-1][1].header.pub_time_ns   # a map a time jump held back: the last map's publication
            # every map that arrived together in one batched update (somv2v/channel/batch.py)
            done = gate.process_many([(node_topic_of(remaps, topic), m) for topic, m, _ in items])
            publish_frame(done, out, sent, start_ns, time.time_ns(), recent_ms, node.counters)
    finally:
        node.close()
