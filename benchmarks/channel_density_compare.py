"""The proposed channel model fed by different density maps, set by set (what ScaR's quality is worth to the channel).

    python benchmarks/channel_density_compare.py "shipped ScaR=out/channel_validation" \
        "scar_fast=out/cv_fast" "label (oracle)=out/cv_label"

Each folder is a `scripts/channel_validation.sh` run (V=..., DENSITY=...): one sub-folder per set with its
error_table.json. Prints, per set and feed, the proposed model's TACF RMSE and DPSD W1 (mean ± bootstrap SE
over the unordered links), |TACF| at 20 ms and the RMS Doppler spread beside the RT's, and its paired Δ to
the closest baseline (> 0: the proposed model is better). The baselines do not read the maps, so their
numbers are the same in every run; "proposed, LiDAR placement" reads them too and is left out here.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from channel_summary import BASELINES   # this script's folder is on sys.path

SETS = (("tableI", "Table I"), ("urban_high", "urban"), ("urban_medium", "urban"), ("urban_low", "urban"),
        ("heldout_crossroad", "crossroad (held out)"), ("heldout_tjunction", "tjunction (held out)"),
        ("heldout_straight", "straight (held out)"))


def rows(feeds: list[tuple[str, Path]], view: str = "sub"):
    for folder, label in SETS:
        docs = [(name, json.loads((root / folder / "error_table.json").read_text())) for name, root in feeds]
        for vtd in docs[0][1]["sets"]:
            for name, doc in docs:
                v = doc["sets"][vtd]["views"][view]
                p, rt = v["proposed"], v["rt"]
                d_rmse = min(v[b]["d_rmse"] for b in BASELINES if b in v)
                d_w1 = min(v[b]["d_w1"] for b in BASELINES if b in v)
                yield (f"{vtd}, {label}", name, f"{p['rmse']:.3f} ± {p['rmse_se']:.3f}", f"{p['w1']:.1f} ± {p['w1_se']:.1f}",
                       f"{p['tacf20']:.3f} (RT {rt['tacf20']:.3f})", f"{p['dspread']:.0f} (RT {rt['dspread']:.0f})",
                       f"{d_rmse:+.3f}", f"{d_w1:+.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("feeds", nargs="+", metavar="NAME=FOLDER")
    ap.add_argument("--view", default="sub", choices=("sub", "one"))
    a = ap.parse_args(argv)
    feeds = []
    for spec in a.feeds:
        name, _, root = spec.partition("=")
        if not root or not Path(root).is_dir():
            raise SystemExit(f"channel_density_compare: {spec!r}: give NAME=FOLDER of a channel_validation.sh run")
        feeds.append((name, Path(root)))
    print("| data | maps | RMSE \\|TACF\\| | W1 DPSD (Hz) | \\|TACF\\| @ 20 ms | RMS Doppler spread (Hz) "
          "| closest baseline Δ RMSE | closest Δ W1 |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows(feeds, a.view):
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
