"""Log somv2v messages to foxglove-sdk channels of one Context (a WebSocket server or an MCAP file sinks it).

Topics (Foxglove side):
  /tf                      foxglove.FrameTransforms   world -> each vehicle
  /<vehicle>/points        foxglove.PointCloud        the scan, in the vehicle's frame
  /scene/vehicles          foxglove.SceneUpdate       vehicles and link lines
  /links/<link>/scene      foxglove.SceneUpdate       density grid, scatterers by class, clusters, VR, link
  /links/<link>/summary    JSON (schema somv2v.LinkSummary)  K, delay spread, Doppler spread, path gain, latency
"""
from __future__ import annotations

import numpy as np

from . import scene

SUMMARY_SCHEMA_NAME = "somv2v.LinkSummary"
# each topic (a template over the vehicle or link name) and its foxglove channel kind, in one place
POINTS, TF, VEHICLES, SCENE, SUMMARY = "/{}/points", "/tf", "/scene/vehicles", "/links/{}/scene", "/links/{}/summary"
KINDS = {POINTS: "PointCloudChannel", TF: "FrameTransformsChannel", VEHICLES: "SceneUpdateChannel",
         SCENE: "SceneUpdateChannel", SUMMARY: "json"}


# Scans of different vehicles this close in stamp are one frame of the vehicles scene: scar's default
# sync_tolerance_ms (nodes/scar.py), so two free-running sensors a few ms apart are drawn together.
SYNC_TOLERANCE_NS = 25_000_000
# A vehicle heard within this long (by stamp) is expected in every frame; one not heard longer has left, and the
# frames go on without it. A frame still missing an expected vehicle is drawn when the next frame begins.
GONE_NS = 1_000_000_000


def message_problem(topic: str | None, m) -> str | None:
    """Why the view does not draw this decoded somv2v message, or None: the content checks of the nodes'
    input guard (a scan with a non-finite pose, a map with an empty grid), a name that is not its topic's
    (msgs/README.md: a scan's vehicle matches /<vehicle>/lidar, a link's messages are on /links/<link>/...), and
    a stamp that Foxglove's Timestamp (uint32 seconds) cannot hold. Shared by the live node and bag export."""
    from somv2v.input_guard import check_density_map, check_scan
    stamp = m.header.stamp_ns
    if not 0 <= stamp <= scene.MAX_STAMP_NS:
        return f"stamp {stamp} ns is past what Foxglove's Timestamp holds (uint32 seconds, to 2106)"
    kind = type(m).__name__
    if kind == "LidarScan":
        if topic is not None and topic != f"/{m.vehicle}/lidar":
            return f"scan of {m.vehicle!r} on {topic}"
        return check_scan(m.points, m.pose, m.velocity)
    if topic is not None and not topic.startswith(f"/links/{m.link}/"):
        return f"{kind} of link {m.link!r} on {topic}"
    if kind == "ScattererMap":
        bad = check_density_map(m.density, m.box, m.features, m.tx_pose, m.rx_pose, m.tx_velocity, m.rx_velocity,
                                m.n_valid)
        if bad:
            return bad
        if not np.isfinite(np.asarray(m.scatterers, np.float64)).all():
            return "sampled scatterers not finite"
    return None


class ViewPublisher:
    def __init__(self, context=None, links=(), max_points: int = 0):
        import foxglove
        from foxglove import channels as ch
        self._fg, self._ch, self.context = foxglove, ch, context
        self.links = list(links)
        self.max_points = max_points
        self._channels = {}
        self.latest_scans = {}   # vehicle -> newest LidarScan
        self._frame = {}         # the vehicles scene's frame being gathered: vehicle -> scan
        self._frame_done = False
        self.counts = {"points": 0, "tf": 0, "vehicles": 0, "scene": 0, "summary": 0}

    def _channel(self, template, name=""):
        topic = template.format(name)
        c = self._channels.get(topic)
        if c is None:
            kw = {"context": self.context} if self.context is not None else {}
            kind = KINDS[template]
            if kind == "json":
                schema = self._fg.Schema(name=SUMMARY_SCHEMA_NAME, encoding="jsonschema",
                                         data=scene.summary_schema_bytes())
                c = self._fg.Channel(topic, schema=schema, message_encoding="json", **kw)
            else:
                c = getattr(self._ch, kind)(topic, **kw)
            self._channels[topic] = c
        return c

    def advertise(self, vehicles) -> list:
        """Create every channel of these vehicles and the links now, before a client connects: a client
        then gets them all in the server's first advertisement. A channel created while a client is
        connected is advertised to it at once, and a subscription that comes back before the server has
        registered the channel is refused ("attempted to subscribe to unknown channel"), after which that
        client never gets the topic (seen with /Car2/points and /links/Car1-Car2/summary)."""
        for v in vehicles:
            self._channel(POINTS, v)
        self._channel(TF)
        self._channel(VEHICLES)
        for l in self.links:
            self._channel(SCENE, l)
            self._channel(SUMMARY, l)
        return sorted(self._channels)

    def _open(self, template, name=""):
        """The channel, or None while nobody (no client subscription, no file) would receive it:
        the message is then not even built (has_sinks follows the WebSocket subscriptions)."""
        c = self._channel(template, name)
        return c if c.has_sinks() else None

    def watched_scenes(self, links):
        """Links whose scene channel a client subscribes to (the channels are advertised here, up front)."""
        return [l for l in links if self._channel(SCENE, l).has_sinks()]

    def accept(self, topic: str | None, m, vehicles=None) -> str | None:
        """Why this message is not drawn (message_problem, or a vehicle / link this view was not set up with:
        a hostile publisher's names would each open, advertise and keep a channel), or None."""
        bad = message_problem(topic, m)
        if bad:
            return bad
        if type(m).__name__ == "LidarScan":
            if vehicles is not None and m.vehicle not in vehicles:
                return f"vehicle {m.vehicle!r} is not one of this view's"
        elif m.link not in self.links:
            return f"link {m.link!r} is not one of this view's"
        return None

    def scan(self, msg, log_time_ns=None):
        """A LidarScan: its cloud, its transform, and (through frame_done) the vehicles scene."""
        self.latest_scans[msg.vehicle] = msg
        self._gather(msg, log_time_ns)
        c = self._open(POINTS, msg.vehicle)
        if c is not None:
            c.log(scene.point_cloud(msg, self.max_points), log_time=log_time_ns)
            self.counts["points"] += 1
        c = self._open(TF)
        if c is not None:
            c.log(scene.frame_transforms([msg]), log_time=log_time_ns)
            self.counts["tf"] += 1

    def _gather(self, msg, log_time_ns) -> None:
        """Add a scan to the frame being gathered; a scan stamped past the frame's tolerance starts the next
        frame, and draws the last one first if it was never complete (a vehicle missed it)."""
        t = msg.header.stamp_ns
        if self._frame:
            t0 = min(s.header.stamp_ns for s in self._frame.values())
            if t < t0 - SYNC_TOLERANCE_NS:
                return   # late: that frame is gone
            if t - t0 <= SYNC_TOLERANCE_NS and msg.vehicle not in self._frame:
                self._frame[msg.vehicle] = msg
                return
            if t - t0 <= SYNC_TOLERANCE_NS:
                return   # a second scan of one vehicle within a frame: the first stays
            self.flush(log_time_ns)
        self._frame, self._frame_done = {msg.vehicle: msg}, False

    def frame_done(self, vehicles, log_time_ns=None) -> bool:
        """The vehicles and link lines of the frame being gathered, once it holds every vehicle heard lately
        (within GONE_NS): scans whose stamps lie within SYNC_TOLERANCE_NS are one frame, as scar pairs them,
        and a vehicle gone quiet does not stop the others being drawn (its box only stops)."""
        if not self._frame or self._frame_done:
            return False
        t = max(s.header.stamp_ns for s in self._frame.values())
        expected = {v for v in vehicles
                    if v in self.latest_scans and t - self.latest_scans[v].header.stamp_ns <= GONE_NS}
        if not expected <= set(self._frame):
            return False
        return self.flush(log_time_ns)

    def flush(self, log_time_ns=None) -> bool:
        """Draw the frame being gathered now, with the vehicles it has (an export's last frame, a frame a
        vehicle missed)."""
        if not self._frame or self._frame_done:
            return False
        self._frame_done = True
        c = self._open(VEHICLES)
        if c is None:
            return False
        t = max(s.header.stamp_ns for s in self._frame.values())
        heard = {v: tuple(float(x) for x in s.pose[:3]) for v, s in self.latest_scans.items()
                 if abs(t - s.header.stamp_ns) <= GONE_NS}
        c.log(scene.vehicles_scene(list(self._frame.values()), self.links, heard), log_time=log_time_ns)
        self.counts["vehicles"] += 1
        return True

    def scatterers(self, smap, log_time_ns=None):
        """A ScattererMap (with the channel node's sampled scatterers, or the scar node's density only)."""
        c = self._open(SCENE, smap.link)
        if c is not None:
            tf = scene.map_frame_transform(smap)
            t = self._open(TF) if tf is not None else None
            if t is not None:   # the map's street-aligned frame, before the scene drawn in it
                t.log(tf, log_time=log_time_ns)
                self.counts["tf"] += 1
            c.log(scene.link_scene(smap), log_time=log_time_ns)
            self.counts["scene"] += 1

    def channel(self, state, latency_ms=None, log_time_ns=None):
        c = self._open(SUMMARY, state.link)
        if c is not None:
            c.log(scene.summary(state, latency_ms), log_time=log_time_ns)
            self.counts["summary"] += 1

    def close(self):
        for c in self._channels.values():
            try:
                c.close()
            except Exception:
                pass
        self._channels.clear()
