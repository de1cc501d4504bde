"""Benchmark: a ScaR model on the crossroad with its street facades moved back (issue 10, finding 2).

    .venv/bin/python benchmarks/facades_moved.py --out /tmp/facades [--shift 3] [--vtd low]
        [--snapshots 1356-1365] [--model M.onnx]

Writes a copy of the shipped crossroad whose building sides that face the streets (|x| or |y|
= 14 m) move ``--shift`` m away from them, builds the same snapshots of the original and the
moved world (default BuildConfig, so labels and LiDAR are as in the shipped dataset), and runs
``somv2v evaluate`` on both. A model that learnt the specular geometry keeps its figures; one
that learnt which facade segments light up loses them. The snapshots are in the crossroad's
test split, so the shipped model never trained on them.
"""

import argparse
import subprocess
import sys
from pathlib import Path

import yaml


def moved_scenario(src: Path, dst: Path, shift: float) -> Path:
    raw = yaml.safe_load(src.read_text())
    for b in raw["buildings"]:
        b["footprint"] = [(abs(v) + shift) * (1 if v > 0 else -1) if abs(abs(v) - 14.0) < 1e-9 else v
                          for v in b["footprint"]]
    raw["name"] = f"{raw.get('name', 'scenario')}_facades_{shift:g}m_back"
    dst.write_text(yaml.safe_dump(raw, sort_keys=False))
    return dst


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--shift", type=float, default=3.0)
    ap.add_argument("--vtd", default="low")
    ap.add_argument("--snapshots", default="1356-1365")
    ap.add_argument("--model", default=None)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()

    from somv2v.world.dataset import BuildConfig, build_dataset
    from somv2v.world.scenario import DEFAULT_SCENARIO, load_scenario

    a, _, b = args.snapshots.partition("-")
    snaps = list(range(int(a), int(b or a) + 1))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    moved = moved_scenario(Path(DEFAULT_SCENARIO), out / "crossroad_moved.yaml", args.shift)
    for name, sc in (("original", load_scenario()), ("moved", load_scenario(moved))):
        build_dataset(out / name, sc, [args.vtd], snaps, BuildConfig(), workers=args.workers, progress=False)
    for name in ("original", "moved"):
        cmd = [sys.executable, "-m", "runtime.cli", "evaluate", "--data", str(out / name), "--vtd", args.vtd,
               "--json", str(out / f"{name}.json")] + (["--model", args.model] if args.model else [])
        r = subprocess.run(cmd, capture_output=True, text=True)
        print(f"== {name} world (snapshots {args.snapshots}, {args.vtd} VTD)")
        print(r.stdout if r.returncode == 0 else r.stderr)


if __name__ == "__main__":
    main()
