"""The street frame's switch rule, measured per pair on held-out scenes (somv2v/scar/street_frame.py: SWITCH_GAIN).

    .venv/bin/python benchmarks/street_frame_gains.py --data DATA_VAL --split val [--angles 0,5,10,37]

For every link pair of every snapshot: the pair's two regenerated LiDAR clouds, turned by each angle, and the
estimate's gain (the best yaw's score over the world frame's). On the generated worlds the streets run along the
axes, so at 0 degrees the gain is the noise the rule must ignore, and at the other angles the gain a real turn
gives. Prints the percentiles and the count of estimates more than 0.5 degrees off.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--vtds", default="high,medium,low")
    ap.add_argument("--angles", default="0,5,10,37")
    a = ap.parse_args(argv)
    from scar_turned_worlds import _turn

    from somv2v.scar import street_frame as sf
    from somv2v.scar.augment import PointStore
    from somv2v.scar.data import load_split
    from somv2v.scar.features import VehicleCloud
    sf.warm_up()
    print(f"{a.data} ({a.split}); switch rule: gain >= {sf.SWITCH_GAIN}, peak ratio >= {sf.MIN_PEAK_RATIO}, "
          f"turn >= {sf.MIN_SWITCH_DEG} deg")
    for vtd in a.vtds.split(","):
        te = load_split(a.data, [vtd], a.split)
        store = PointStore.build(a.data, [vtd], te)
        for deg in (float(x) for x in a.angles.split(",")):
            rows = []
            for g, cl in enumerate(store.clouds):
                for tx, rx in sorted({tuple(sorted(sc[1:])) for sc in store.sample_clouds if sc[0] == g}):
                    e = sf.estimate(*sf.tall_points([VehicleCloud(_turn(cl[v], deg), filtered=True) for v in (tx, rx)]))
                    if e is not None:
                        rows.append(e)
            r = np.array(rows)
            err = np.abs((r[:, 0] - deg + 45.0) % 90.0 - 45.0)
            p = np.percentile(r[:, 1], [0, 5, 50, 95, 100])
            print(f"{vtd:6s} turned {deg:5.1f} deg: {len(r)} pairs, gain min {p[0]:.2f} p5 {p[1]:.2f} median {p[2]:.2f} "
                  f"p95 {p[3]:.2f} max {p[4]:.2f}; peak ratio min {r[:, 2].min():.2f}; estimate > 0.5 deg off: "
                  f"{int((err > 0.5).sum())}, max {err.max():.2f} deg", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
