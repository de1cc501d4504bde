"""The live `foxglove` node, seen by a plain Foxglove WebSocket client (`websockets`, subprotocol
foxglove.websocket.v1): advertisements, then PointCloud, SceneUpdate, FrameTransforms (protobuf, decoded
from the advertised schemas) and the JSON link summaries, at the 10 Hz of the pipeline."""
import base64
import json
import os
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("foxglove")
websockets_sync = pytest.importorskip("websockets.sync.client")

from runtime.graph import free_port, stop_process  # noqa: E402
from somv2v.view.decode import SchemaDecoder  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]
LINKS = ["Car1-Car2", "Car2-Car1"]
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


@pytest.fixture()
def live_graph(tmp_path):
    port = free_port()
    nodes = [{"node": "lidar_sim", "params": {"vtd": "high", "vehicles": ["Car1", "Car2"], "rate_hz": 10, "loop": True}},
             {"node": "scar", "params": {"links": LINKS}},
             {"node": "channel", "params": {"links": LINKS}},
             {"node": "foxglove", "params": {"port": port, "links": LINKS, "max_points": 5000}}]
    lf = tmp_path / "view.yaml"
    lf.write_text(yaml.safe_dump({"master": "auto", "nodes": nodes}))
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}", OMP_NUM_THREADS="1")
    log = open(tmp_path / "launch.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", str(lf)], env=env, stdout=log,
                            stderr=subprocess.STDOUT)
    try:
        yield port, tmp_path / "launch.log"
    finally:
        stop_process(proc, 10)
        log.close()


@pytest.fixture()
def imported_bag_view(tmp_path):
    """The README's path: a ROS 2 bag -> `somv2v bag import` -> launch/bag_view.yaml (replay, scar, channel, view)."""
    pytest.importorskip("rosbags")
    from . import io_fixtures as fx
    fx.write_rosbag(tmp_path / "my_ros2_bag", fx.simulated(("Car1", "Car2"), 10), 2, "mcap", "tf")
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "import", str(tmp_path / "my_ros2_bag"),
                        "--map", "/Car1/points=Car1,/Car2/points=Car2", "--origin", "first", "-o",
                        str(tmp_path / "mine.mcap")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    port = free_port()
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}", OMP_NUM_THREADS="1")
    log = open(tmp_path / "launch.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "launch", "launch/bag_view.yaml",
                             f"replay.bag:={tmp_path / 'mine.mcap'}", "links:=[Car1-Car2,Car2-Car1]",
                             f"foxglove.port:={port}"], env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        yield port, tmp_path / "launch.log"
    finally:
        stop_process(proc, 10)
        log.close()


def connect(port, timeout_s=60):
    end = time.monotonic() + timeout_s
    while True:
        try:
            # foxglove.websocket.v1 is the protocol's historical name; foxglove-sdk >= 0.2x serves it only as
            # foxglove.sdk.v1 (same framing), so a client offers both
            return websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                           open_timeout=2, max_size=None)
        except (OSError, TimeoutError):
            if time.monotonic() > end:
                raise
            time.sleep(0.3)


def test_websocket_client_decodes_the_live_view(live_graph):
    port, log_path = live_graph
    with connect(port) as ws:
        got, channels = receive(ws, log_path)
    check_view(got, channels)


def test_readme_one_command_from_a_ros2_bag_to_a_live_channel(imported_bag_view):
    port, log_path = imported_bag_view
    with connect(port) as ws:
        got, channels = receive(ws, log_path)
    check_view(got, channels, max_points=30000)   # bag_view.yaml's


def receive(ws, log_path):
    """Subscribe to every wanted channel as it is advertised; decode the messages of 3 s once all flow."""
    assert ws.subprotocol in SUBPROTOCOLS
    channels = {}
    want = {"/tf", "/Car1/points", "/Car2/points", "/scene/vehicles"} | \
        {f"/links/{l}/{k}" for l in LINKS for k in ("scene", "summary")}
    subscribed = {}    # topic -> channel id
    by_sub = {}        # subscription id -> channel (a topic advertised again gets a new id and a new subscription)
    dec = SchemaDecoder()
    got = {}           # topic -> [(log_time, decoded)]
    end = time.monotonic() + 90
    window_end = None
    while time.monotonic() < end:
        try:
            raw = ws.recv(timeout=1.0)
        except TimeoutError:
            continue
        if isinstance(raw, str):
            op = json.loads(raw)
            if op["op"] == "unadvertise":
                # the server withdrew these channels: forget them, so that advertising them again (the same id
                # or a new one) subscribes again ("attempted to subscribe to unknown channel" otherwise)
                for cid in op["channelIds"]:
                    channels.pop(cid, None)
                    for t in [t for t, i in subscribed.items() if i == cid]:
                        del subscribed[t]
            if op["op"] == "advertise":
                for c in op["channels"]:
                    channels[c["id"]] = c
                new = [c for c in op["channels"] if c["topic"] in want and c["id"] not in subscribed.values()]
                subs = []
                for c in new:
                    # a counter, not len(subscribed): a re-advertised topic replaces its entry there, and
                    # the next id would collide with a live subscription (messages then land on the wrong topic)
                    sid = len(by_sub) + 1
                    subscribed[c["topic"]] = c["id"]
                    by_sub[sid] = c
                    subs.append({"id": sid, "channelId": c["id"]})
                if subs:
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            continue
        if raw[0] != 0x01:       # not a message data frame (the sdk.v1 protocol has other binary ops)
            continue
        sid, log_time = struct.unpack_from("<IQ", raw, 1)
        c = by_sub.get(sid)
        if c is None:
            continue
        # keep the raw frame; decode only the last one per topic at the end. Decoding every 400 kB cloud as
        # it came made this client slower than the 10 Hz stream, and the server drops what a slow client
        # cannot take: with one vehicle's cloud always queued first, the other's was dropped every frame
        got.setdefault(c["topic"], []).append((log_time, raw, c))
        if window_end is None and set(got) >= want:
            window_end = time.monotonic() + 3.0                 # every topic flows: count for 3 s more
            for k in got:
                got[k] = []
        if window_end is not None and time.monotonic() > window_end:
            break
    assert window_end is not None, f"topics never seen: {sorted(want - set(got))}\n{log_path.read_text()[-2000:]}"
    out = {}
    for topic, items in got.items():
        if not items:
            out[topic] = []
            continue
        t, raw, c = items[-1]
        schema = base64.b64decode(c["schema"]) if c["encoding"] == "protobuf" else b""
        last = dec.decode(c["schemaName"], c["encoding"], schema, raw[13:])
        out[topic] = [(x[0], None) for x in items[:-1]] + [(t, last)]
    return out, channels


def check_view(got, channels, max_points=5000):
    by_topic = {c["topic"]: c for c in channels.values()}
    assert by_topic["/Car1/points"]["schemaName"] == "foxglove.PointCloud"
    assert by_topic["/links/Car1-Car2/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert by_topic["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert by_topic["/links/Car1-Car2/summary"]["encoding"] == "json"
    assert json.loads(by_topic["/links/Car1-Car2/summary"]["schema"])["title"] == "somv2v.LinkSummary"
    # the point cloud: float32 x, y, z in the vehicle's frame
    pc = got["/Car1/points"][-1][1]
    assert pc.frame_id == "Car1" and pc.point_stride == 12 and [f.name for f in pc.fields] == ["x", "y", "z"]
    pts = np.frombuffer(pc.data, np.float32).reshape(-1, 3)
    assert 1000 < len(pts) <= max_points and np.isfinite(pts).all()
    # the link scene: density grid, scatterers, clusters, VR ellipse
    su = got["/links/Car1-Car2/scene"][-1][1]
    ids = {e.id for e in su.entities}
    assert ids == {f"Car1-Car2/{k}" for k in ("density", "scatterers", "clusters", "vr")}
    vr = next(e for e in su.entities if e.id == "Car1-Car2/vr")
    assert len(vr.lines[0].points) == 72
    tf = got["/tf"][-1][1]
    assert {t.child_frame_id for t in tf.transforms} <= {"Car1", "Car2"} and tf.transforms[0].parent_frame_id == "world"
    s = got["/links/Car1-Car2/summary"][-1][1]
    assert s["link"] == "Car1-Car2" and s["n_paths"] >= 1 and s["latency_ms"] > 0
    for key in ("k_factor_db", "rms_delay_spread_ns", "doppler_spread_hz", "path_gain_db", "distance_m"):
        assert key in s
    # 10 Hz: 3 s of the window hold ~30 summaries per link (the simulator re-anchors if it falls behind)
    rates = {t: len(v) / 3.0 for t, v in got.items()}
    print("rates (Hz):", {t: round(r, 1) for t, r in sorted(rates.items())})
    for l in LINKS:
        assert rates[f"/links/{l}/summary"] >= 8.0, rates
        assert rates[f"/links/{l}/scene"] >= 8.0, rates
    # once per frame (10 Hz), not once per scan (20 Hz with two vehicles); the window may start on a backlog
    assert rates["/Car1/points"] >= 8.0 and 8.0 <= rates["/scene/vehicles"] <= 13.0, rates


def test_the_committed_layout_shows_what_the_view_publishes():
    from pathlib import Path

    from runtime.client import all_link_names
    from somv2v.view.scene import SUMMARY_SCHEMA
    layout = json.loads((Path(__file__).resolve().parents[1] / "docs/foxglove/somv2v_layout.json").read_text())
    cfg = layout["configById"]
    published = {"/scene/vehicles"} | {f"/Car{i}/points" for i in range(1, 7)} | \
        {f"/links/{l}/scene" for l in all_link_names()}
    three_d = next(v for k, v in cfg.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= published and three_d["followTf"] == "world"
    plots = [v for k, v in cfg.items() if k.startswith("Plot!")]
    assert len(plots) == 5
    for p in plots:
        for path in p["paths"]:
            topic, field = path["value"].rsplit(".", 1)
            assert topic.startswith("/links/") and topic.endswith("/summary") and field in SUMMARY_SCHEMA["properties"]


def test_nothing_is_built_while_nobody_subscribes():
    import foxglove

    from msgs import examples
    from somv2v.view.publisher import ViewPublisher
    ctx = foxglove.Context()
    server = foxglove.start_server(port=free_port(), context=ctx)
    try:
        view = ViewPublisher(ctx, ["A-B"])
        view.scan(examples.lidar_scan("A"))
        view.scatterers(examples.scatterer_map("A-B"))
        view.channel(examples.channel_state("A-B"), 5.0)
        assert view.counts == {"points": 0, "tf": 0, "vehicles": 0, "scene": 0, "summary": 0}
    finally:
        server.stop()


def test_every_channel_is_in_a_new_clients_first_advertisement():
    """A channel created while a client is connected races that client's subscription ("attempted to
    subscribe to unknown channel"; the live test lost /Car2/points that way), so the node creates
    them all before a client can connect, and a client gets them in the server's first advertisement."""
    import foxglove

    from somv2v.view.publisher import ViewPublisher
    ctx = foxglove.Context()
    view = ViewPublisher(ctx, ["A-B", "B-A"])
    topics = view.advertise(["A", "B"])
    port = free_port()
    server = foxglove.start_server(port=port, context=ctx)
    try:
        with websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS) as ws:
            seen, end = set(), time.monotonic() + 10
            while time.monotonic() < end and not seen >= set(topics):
                try:
                    raw = ws.recv(timeout=1.0)
                except TimeoutError:
                    continue
                if isinstance(raw, str) and json.loads(raw)["op"] == "advertise":
                    seen |= {c["topic"] for c in json.loads(raw)["channels"]}
        assert set(topics) == {"/A/points", "/B/points", "/tf", "/scene/vehicles", "/links/A-B/scene",
                               "/links/B-A/scene", "/links/A-B/summary", "/links/B-A/summary"}
        assert seen >= set(topics), sorted(set(topics) - seen)
    finally:
        server.stop()


def test_the_summary_tells_a_blocked_los_from_los_only():
    # a client probe, 23rd session: k_factor_db was null for -inf (LoS blocked) and +inf (LoS only) alike
    from msgs import examples
    from somv2v.view.scene import SUMMARY_SCHEMA, summary
    got = {}
    for k in (6.0, -np.inf, np.inf, np.nan):
        st = examples.channel_state("A-B")
        st.summary["k_factor_db"] = k
        s = json.loads(json.dumps(summary(st, 5.0), allow_nan=False))   # plain JSON: no Infinity / NaN
        got[str(k)] = (s["k_factor_db"], s["k_factor_inf"])
    assert got == {"6.0": (6.0, None), "-inf": (None, "-inf"), "inf": (None, "+inf"), "nan": (None, None)}
    assert set(SUMMARY_SCHEMA["properties"]["k_factor_inf"]["enum"]) == {"-inf", "+inf", None}
