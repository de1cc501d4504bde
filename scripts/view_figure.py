"""docs/figures/foxglove_view.png: simulated scans of the six link vehicles -> ScaR + channel model
in-process (runtime.offline) -> `bag export --foxglove` -> the picture, drawn from that MCAP only.

    .venv/bin/python scripts/view_figure.py [--seconds 3] [--link Car1-Car3] [--out docs/figures/foxglove_view.png]
"""
import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--first-snapshot", type=int, default=400)
    ap.add_argument("--link", default="Car1-Car3")
    ap.add_argument("--out", default="docs/figures/foxglove_view.png")
    a = ap.parse_args()
    from nodes.lidar_sim import simulate_to_bag
    from runtime.bag_export import export_foxglove
    from runtime.client import all_link_names
    from runtime.offline import process_bag
    from somv2v.view.figure import render
    with tempfile.TemporaryDirectory() as d:
        scans, full, view = Path(d) / "scans.mcap", Path(d) / "full.mcap", Path(d) / "view.mcap"
        simulate_to_bag(scans, seconds=a.seconds, first_snapshot=a.first_snapshot)
        process_bag(scans, full, all_link_names())
        export_foxglove(full, view, max_points=20000)
        print(render(view, a.out, a.link))


if __name__ == "__main__":
    main()
