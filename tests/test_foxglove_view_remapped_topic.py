"""Re-review (Foxglove view accept): the live foxglove node now refuses a scan whose bus topic is not
/<vehicle>/lidar (ViewPublisher.accept -> message_problem, given the *resolved* topic that Node.poll returns).
A documented remap (docs/streaming.md, launch files: `remap: {/Car1/lidar: /sim/Car1/lidar}`; `somv2v run ...
/from:=/to`) therefore blanks the view: every scan of Car1 arrives on /sim/Car1/lidar and is skipped as "scan of
'Car1' on /sim/Car1/lidar". Before the change the remapped scans were drawn (/Car1/points had data)."""
import time

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets.sync.client")

from msgs import examples  # noqa: E402
from runtime.graph import free_port  # noqa: E402
from tests import test_foxglove_view_hostile as H  # noqa: E402

pytestmark = [pytest.mark.timeout(60), pytest.mark.filterwarnings("ignore::DeprecationWarning")]


class RemappedView(H.LiveView):
    def __init__(self, tmp_path):
        import os
        import subprocess
        import sys
        self.port = free_port()
        self.master_uri = f"tcp://127.0.0.1:{free_port()}"
        env = dict(os.environ, SOMV2V_MASTER_URI=self.master_uri, PYTHONPATH=str(H.ROOT), OMP_NUM_THREADS="1")
        self.log_path = tmp_path / "view.log"
        self.log = open(self.log_path, "w")
        self.master = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "master"], env=env,
                                       stdout=self.log, stderr=subprocess.STDOUT)
        self.fox = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "foxglove", f"port:={self.port}",
                                     "links:=[Car1-Car2]", "/Car1/lidar:=/sim/Car1/lidar"], env=env,
                                    stdout=self.log, stderr=subprocess.STDOUT)
        self.ws, self.channels, self.subs = None, {}, {}


def test_remapped_scans_are_drawn(tmp_path, monkeypatch):
    v = RemappedView(tmp_path)
    monkeypatch.setenv("SOMV2V_MASTER_URI", v.master_uri)
    node = None
    try:
        v.connect()
        v.pump(1.5, subscribe={"/Car1/points"})
        node, pub = H.publisher("/sim/Car1/lidar", "LidarScan")
        assert node.wait_for_subscribers(timeout_s=15), "the foxglove node never subscribed to the remapped topic"
        time.sleep(0.5)
        got = []
        for k in range(10):
            pub.publish(examples.lidar_scan("Car1", seq=k, n_points=50, stamp_ns=(k + 1) * 100_000_000))
            node.spin_once(0.05)
            got += v.pump(0.1)
        got += v.pump(1.5)
    finally:
        if node is not None:
            node.close()
        v.close()
    clouds = [1 for c, _ in got if c["topic"] == "/Car1/points"]
    log = v.log_path.read_text()
    assert clouds, "no cloud of Car1 reached the client; the node's log:\n" + \
        "\n".join(l for l in log.splitlines() if "skipped" in l)[-800:]
