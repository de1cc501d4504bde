"""Log somv2v messages to foxglove-sdk channels of one Context (a WebSocket server or an MCAP file sinks it).

Topics (Foxglove side):
  /tf                      foxglove.FrameTransforms   world -> each vehicle
  /<vehicle>/points        foxglove.PointCloud        the scan, in the vehicle's frame
  /scene/vehicles          foxglove.SceneUpdate       vehicles and link lines
  /links/<link>/scene      foxglove.SceneUpdate       density grid, scatterers by class, clusters, VR, link
  /links/<link>/summary    JSON (schema somv2v.LinkSummary)  K, delay spread, Doppler spread, path gain, latency
"""
from __future__ import annotations

from . import scene

SUMMARY_SCHEMA_NAME = "somv2v.LinkSummary"
# each topic (a template over the vehicle or link name) and its foxglove channel kind, in one place
POINTS, TF, VEHICLES, SCENE, SUMMARY = "/{}/points", "/tf", "/scene/vehicles", "/links/{}/scene", "/links/{}/summary"
KINDS = {POINTS: "PointCloudChannel", TF: "FrameTransformsChannel", VEHICLES: "SceneUpdateChannel",
         SCENE: "SceneUpdateChannel", SUMMARY: "json"}


class ViewPublisher:
    def __init__(self, context=None, links=(), max_points: int = 0):
        import foxglove
        from foxglove import channels as ch
        self._fg, self._ch, self.context = foxglove, ch, context
        self.links = list(links)
        self.max_points = max_points
        self._channels = {}
        self.latest_scans = {}   # vehicle -> newest LidarScan
        self._vehicles_stamp = None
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

    def scan(self, msg, log_time_ns=None):
        """A LidarScan: its cloud, its transform, and the vehicles scene."""
        self.latest_scans[msg.vehicle] = msg
        c = self._open(POINTS, msg.vehicle)
        if c is not None:
            c.log(scene.point_cloud(msg, self.max_points), log_time=log_time_ns)
            self.counts["points"] += 1
        c = self._open(TF)
        if c is not None:
            c.log(scene.frame_transforms([msg]), log_time=log_time_ns)
            self.counts["tf"] += 1

    def frame_done(self, vehicles, log_time_ns=None) -> bool:
        """The vehicles and link lines, once per frame: when every vehicle's newest scan has the same, new stamp."""
        scans = [self.latest_scans.get(v) for v in vehicles]
        if not scans or any(s is None for s in scans):
            return False
        stamp = scans[0].header.stamp_ns
        if any(s.header.stamp_ns != stamp for s in scans) or stamp == self._vehicles_stamp:
            return False
        self._vehicles_stamp = stamp
        c = self._open(VEHICLES)
        if c is None:
            return False
        c.log(scene.vehicles_scene(scans, self.links), log_time=log_time_ns)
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
