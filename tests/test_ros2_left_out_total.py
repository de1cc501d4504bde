"""Re-review (bag export --ros2 note): `warning: left out N of M messages` adds the somv2v messages left out to
sum(write_ros2's counts), which counts *ROS 2* messages: each LidarScan is written as three (PointCloud2, Odometry
and a /tf TFMessage; a ScattererMap as two when its frame needs a /tf). A bag of 10 scans with 1 malformed one says
"left out 1 of 28 messages", where the bag holds 10."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rosbags")

from msgs import examples  # noqa: E402
from runtime.bag import BagWriter  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(60)


def test_ros2_export_left_out_total_counts_the_bags_messages(tmp_path):
    bag = tmp_path / "ten.mcap"
    with BagWriter(bag) as w:
        for k in range(10):
            s = examples.lidar_scan("Car1", seq=k, n_points=20, stamp_ns=(k + 1) * 100_000_000)
            if k == 5:
                w.write("/Car1/lidar", "LidarScan", b"\x81\xa1x\x01", s.header.stamp_ns, s.header.stamp_ns, k)
            else:
                w.write_message("/Car1/lidar", s)
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", "export", str(bag), "--ros2",
                        str(tmp_path / "out_ros2")], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    m = re.search(r"left out (\d+) of (\d+) messages", r.stderr)
    assert m, r.stderr
    assert (int(m.group(1)), int(m.group(2))) == (1, 10), f"the bag holds 10 messages; the note says: {m.group(0)}"
