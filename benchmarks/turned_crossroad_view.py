"""The crossroad turned by 37 degrees through scar and channel, drawn by the view (docs/scar/turned/).

    .venv/bin/python benchmarks/turned_crossroad_view.py [--deg 37] [--out docs/scar/turned/turned_crossroad_view.png]

Simulated scans of snapshots 600-636 (every 4th), their poses and velocities turned about the world origin, through
runtime.offline (scar's street frames, channel), `bag export --foxglove`'s writer and the figure renderer: ScaR's
cells and the sampled scatterers should sit on the turned facades (the map is in frame world_yaw/<deg>).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deg", type=float, default=37.0)
    ap.add_argument("--out", type=Path, default=Path("docs/scar/turned/turned_crossroad_view.png"))
    a = ap.parse_args(argv)
    from nodes.lidar_sim import Sim, to_msg
    from runtime.bag import BagWriter
    from runtime.bag_export import export_foxglove
    from runtime.offline import process_scans
    from somv2v.view.figure import render
    from tests.test_scar_street_frame import turn_scan
    sim = Sim(vtd="high")
    scans = [turn_scan(to_msg(s, 0), a.deg) for k in range(600, 640, 4) for s in sim.scans(k)]
    with tempfile.TemporaryDirectory() as d:
        with BagWriter(Path(d) / "turned.mcap") as w:
            for t, m in process_scans(scans, ["Car1-Car2", "Car2-Car1"]):
                w.write_message(t, m)
        export_foxglove(Path(d) / "turned.mcap", Path(d) / "view.mcap")
        print(render(Path(d) / "view.mcap", a.out, "Car1-Car2", frame=5))
    return 0


if __name__ == "__main__":
    sys.exit(main())
