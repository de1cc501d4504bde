"""Review (Foxglove view): the live `foxglove` node against hostile but well-formed bus messages.

Each test starts a master and the foxglove node (own master URI and WebSocket port), connects a Foxglove
WebSocket client (foxglove.sdk.v1) and publishes on the bus from this process."""
import base64
import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
websockets_sync = pytest.importorskip("websockets.sync.client")
websockets_exc = pytest.importorskip("websockets.exceptions")

from msgs import examples  # noqa: E402
from runtime.graph import free_port, stop_process  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.timeout(60), pytest.mark.filterwarnings("ignore::DeprecationWarning")]


class LiveView:
    def __init__(self, tmp_path, links=("Car1-Car2",)):
        self.port = free_port()
        self.master_uri = f"tcp://127.0.0.1:{free_port()}"
        env = dict(os.environ, SOMV2V_MASTER_URI=self.master_uri, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
        self.log_path = tmp_path / "view.log"
        self.log = open(self.log_path, "w")
        self.master = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "master"], env=env,
                                       stdout=self.log, stderr=subprocess.STDOUT)
        self.fox = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "foxglove", f"port:={self.port}",
                                     f"links:=[{','.join(links)}]"], env=env, stdout=self.log,
                                    stderr=subprocess.STDOUT)
        self.ws, self.channels, self.subs = None, {}, {}

    def connect(self, timeout_s=20):
        end = time.monotonic() + timeout_s
        while True:
            try:
                self.ws = websockets_sync.connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"],
                                                  open_timeout=2, max_size=None)
                return
            except (OSError, TimeoutError):
                if time.monotonic() > end or self.fox.poll() is not None:
                    raise
                time.sleep(0.2)

    def pump(self, seconds, subscribe=()):
        """Read for `seconds`: note advertised channels, subscribe to `subscribe`; return [(channel, payload)]."""
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except websockets_exc.ConnectionClosed:   # the server went away (the node died): nothing more comes
                break
            if isinstance(raw, str):
                op = json.loads(raw)
                if op["op"] == "advertise":
                    new = []
                    for c in op["channels"]:
                        self.channels[c["id"]] = c
                        if c["topic"] in subscribe and c["topic"] not in {x["topic"] for x in self.subs.values()}:
                            sid = len(self.subs) + 1
                            self.subs[sid] = c
                            new.append({"id": sid, "channelId": c["id"]})
                    if new:
                        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if raw[0] == 0x01:
                sid, _ = struct.unpack_from("<IQ", raw, 1)
                if sid in self.subs:
                    out.append((self.subs[sid], raw[13:]))
        return out

    @staticmethod
    def decode(c, payload):
        from somv2v.view.decode import SchemaDecoder
        schema = base64.b64decode(c["schema"]) if c["encoding"] == "protobuf" else b""
        return SchemaDecoder().decode(c["schemaName"], c["encoding"], schema, payload)

    def topics(self):
        return {c["topic"] for c in self.channels.values()}

    def close(self):
        try:
            if self.ws is not None:
                self.ws.close()
        except Exception:
            pass
        stop_process(self.fox, 5)
        stop_process(self.master, 5)
        self.log.close()


@pytest.fixture()
def view(tmp_path, monkeypatch):
    v = LiveView(tmp_path)
    monkeypatch.setenv("SOMV2V_MASTER_URI", v.master_uri)
    try:
        v.connect()
        yield v
    finally:
        v.close()


def publisher(topic, msg_type):
    from runtime.transport import Node
    node = Node("review_probe")
    return node, node.advertise(topic, msg_type)


def publish_to_view(view, topic, msg_type, messages, spin_s=0.05):
    """Publish ``messages`` on ``topic`` once the view subscribes, then let it take them (2 s)."""
    node, pub = publisher(topic, msg_type)
    try:
        assert node.wait_for_subscribers(timeout_s=15), f"the foxglove node never subscribed to {topic}"
        time.sleep(0.5)
        for m in messages:
            pub.publish(m)
            node.spin_once(spin_s)
        view.pump(2.0)
    finally:
        node.close()


def test_a_zero_size_density_map_is_skipped_and_the_node_keeps_running(view):
    """A ScattererMap whose density is 0 x 0 (S = 0 is valid on the wire: the spec gives S no minimum) made
    scene.link_scene divide by zero; ZeroDivisionError is not among the exceptions the node skips, so the
    foxglove node died with a traceback (and a launch's respawn would crash again on the next such map)."""
    view.pump(2.0, subscribe={"/links/Car1-Car2/scene"})   # a client watches the scene: the node subscribes
    maps = []
    for k in range(3):
        m = examples.scatterer_map("Car1-Car2", grid=4, n_scat=0, seq=k)
        m.density = np.zeros((0, 0), np.float32)
        maps.append(m)
    publish_to_view(view, "/links/Car1-Car2/scatterers", "ScattererMap", maps, spin_s=0.2)
    assert view.fox.poll() is None, "foxglove node died:\n" + view.log_path.read_text()[-1500:]


def test_a_scan_whose_vehicle_is_not_its_topics_is_not_served(view):
    """msgs/README.md: a LidarScan's `vehicle` must match its topic /<vehicle>/lidar (else rejected). The view
    takes any name from a scan on /Car1/lidar and makes (and advertises to every client) a new channel
    /<name>/points for it, and keeps its scan: one hostile publisher grows the node's channels without bound."""
    view.pump(1.0)
    publish_to_view(view, "/Car1/lidar", "LidarScan",
                    [examples.lidar_scan(f"Evil{k}", seq=k, n_points=10, stamp_ns=(k + 1) * 100_000_000)
                     for k in range(20)])
    assert view.fox.poll() is None
    stray = sorted(t for t in view.topics() if t.startswith("/Evil"))
    assert not stray, f"{len(stray)} channels advertised for scans of no vehicle of the view: {stray[:5]}"


def test_a_non_finite_pose_is_not_sent_to_the_client(view):
    """nodes/foxglove.py: "A message the view cannot build (non-finite pose, ...) is counted and skipped". A scan
    with a NaN pose (well-formed on the wire; the spec says the pose is finite) goes out as a FrameTransform
    with a NaN translation, which a Foxglove client receives and places Car1 by."""
    view.pump(1.0, subscribe={"/tf"})
    node, pub = publisher("/Car1/lidar", "LidarScan")
    try:
        assert node.wait_for_subscribers(timeout_s=15)
        time.sleep(0.5)
        got = []
        for k in range(5):
            s = examples.lidar_scan("Car1", seq=k, n_points=10, stamp_ns=(k + 1) * 100_000_000)
            s.pose = np.array([np.nan, 2.0, 1.8, 0.1])
            pub.publish(s)
            node.spin_once(0.05)
            got += view.pump(0.3)
        got += view.pump(1.0)
    finally:
        node.close()
    tf = [view.decode(c, p) for c, p in got if c["topic"] == "/tf"]
    bad = [t for m in tf for t in m.transforms if not np.isfinite(t.translation.x)]
    assert not bad, f"{len(bad)} FrameTransforms with a NaN translation reached the client"


def test_a_negative_max_points_is_refused(tmp_path):
    """`bag export --max-points -1` is refused ("give 0 (every point) or a positive count"), but the live node
    takes `max_points:=-5` without a word (runtime.params.get without lo=0) and then serves every cloud as about
    5 points in reverse order (scene.point_cloud slices pts[::ceil(n / -5)])."""
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}", PYTHONPATH=str(ROOT))
    try:
        r = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "foxglove", f"port:={free_port()}",
                            "links:=[Car1-Car2]", "max_points:=-5"], env=env, capture_output=True, text=True,
                           timeout=10)
    except subprocess.TimeoutExpired:
        pytest.fail("the foxglove node took max_points:=-5 and ran")
    assert r.returncode == 2 and "max_points" in r.stderr, r.stderr


def test_a_channel_state_naming_another_link_is_not_served(view):
    """The same for ChannelState: one on /links/Car1-Car2/channel whose `link` says "EvilK-X" makes and advertises a
    channel /links/EvilK-X/summary per name (ViewPublisher._open creates any topic it is asked for)."""
    view.pump(1.0)
    states = []
    for k in range(20):
        st = examples.channel_state("Car1-Car2", seq=k)
        st.link, st.tx, st.rx = f"Evil{k}-X", f"Evil{k}", "X"
        states.append(st)
    publish_to_view(view, "/links/Car1-Car2/channel", "ChannelState", states)
    assert view.fox.poll() is None
    stray = sorted(t for t in view.topics() if "Evil" in t)
    assert not stray, f"{len(stray)} channels advertised for links the view does not show: {stray[:5]}"
