"""Benchmark: reverse-link twins of a dataset (issue 10, review finding 3).

    .venv/bin/python benchmarks/reverse_twins.py --data data [--vtd high,medium,low] [--split test]

For each snapshot, A->B and B->A are paired by their antennas. The script counts the pairs whose
features and boxes are bit-identical, and the pairs whose labels still differ (the ray-traced
paths are reciprocal, so the label should be too), and prints how far apart those labels are.
``somv2v train/evaluate --reverse max|mean|drop`` merges or drops the twins
(``somv2v.scar.data.reverse_links``).
"""

import argparse
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data")
    ap.add_argument("--vtd", default="high,medium,low")
    ap.add_argument("--split", default=None, help="train, val or test (default: all three)")
    args = ap.parse_args()

    from somv2v.errors import DatasetError
    from somv2v.scar.data import load_split, reverse_links
    from somv2v.scar.features import label_cell_area

    for vtd in args.vtd.split(","):
        tot = {"pairs": 0, "label_differs": 0, "features_differ": 0}
        diff_cells = []
        for sp in ([args.split] if args.split else ["train", "val", "test"]):
            try:
                d = load_split(Path(args.data), [vtd], sp, keys=("features", "labels", "boxes", "tx_pos", "rx_pos"))
            except DatasetError:
                continue
            _, st = reverse_links(d, "max")
            for k in tot:
                tot[k] += st[k]
            mean, _ = reverse_links(d, "mean")
            drop, _ = reverse_links(d, "drop")
            # cells where the two labels disagree, in scatterers: |A->B - mean| = half the difference
            area = label_cell_area(drop["boxes"])[:, None, None]
            diff_cells.append(np.rint(2 * np.abs(drop["labels"] - mean["labels"]) * area).sum((1, 2)))
        if not tot["pairs"] and not tot["features_differ"]:
            print(f"{vtd}: no twins found")
            continue
        dc = np.concatenate(diff_cells) if diff_cells else np.zeros(0)
        dc = dc[dc > 0]
        share = 100 * tot["label_differs"] / max(tot["pairs"], 1)
        print(f"{vtd}: {tot['pairs']} twin pairs with identical features ({tot['features_differ']} with differing "
              f"features); labels differ in {tot['label_differs']} ({share:.1f} %)"
              + (f", by sum |N_AB - N_BA| over cells = {dc.mean():.1f} on average (max {dc.max():.0f})"
                 if len(dc) else ""))


if __name__ == "__main__":
    main()
