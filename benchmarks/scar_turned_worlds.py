"""ScaR on held-out worlds turned about the vertical axis, with and without scar's street-aligned frame (issue 10).

    .venv/bin/python benchmarks/scar_turned_worlds.py --data DATA [--split test] [--vtds high,medium,low] \
        [--angles 0,10,22.5,37,45] [--every 1] [--json docs/scar/turned/turned_worlds_test.json] \
        [--png docs/scar/turned/turned_worlds_test.png]

DATA is a dataset with held-out scenes (for the shipped model: `somv2v dataset build --test-scenarios
scenarios/reference/test --every 50 --split-block 150 --split-guard 0 --out DATA`, ~4 min here). Every
generated world has its streets along the world axes, and so had every world ScaR was trained on. This turns
each held-out snapshot's whole world (the regenerated LiDAR clouds, the antennas and the ray-traced
scatterers) by each angle about the origin, then computes the maps and the label as the live node does
(``link_features`` on the clouds, ``scatterer_label`` on the same box) and scores the shipped model:
- ``off``: the maps on the world's axis-aligned grid (scar before the street frame, ``align: off``);
- ``streets``: each pair's grid turned to the direction ``StreetFrame`` estimates from the pair's two clouds,
  as the node does, started from the world frame each snapshot (live, the node also keeps it from frame to
  frame).
The metrics are the paper's (somv2v/scar/metrics.py) at the shipped occupancy cut: P_cla (beside the all-zero
predictor's on the same label), recall and false alarms of the non-zero cells, P_reg. The label is counted on each run's own box, so every row is scored
against the ray-traced truth of its own grid.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _turn(p, deg):
    from msgs.frames import to_world_xy
    return to_world_xy(np.asarray(p, np.float64), deg)


def run(data: Path, split: str, vtd: str, angles, every: int, model, progress: bool = True) -> dict:
    from tqdm import tqdm

    from somv2v.scar.augment import PointStore
    from somv2v.scar.data import load_split
    from somv2v.scar.features import VehicleCloud, link_features, scatterer_label
    from somv2v.scar.metrics import scar_metrics
    from somv2v.scar.street_frame import StreetFrame
    te = load_split(data, [vtd], split)
    store = PointStore.build(data, [vtd], te)
    groups: dict[int, list[int]] = {}
    for i, (g, _, _) in enumerate(store.sample_clouds):
        groups.setdefault(g, []).append(i)
    keys = sorted(groups)[::every]
    out = {}
    for deg in angles:
        for mode in (("streets",) if deg == 0 else ("off", "streets")):
            maps, boxes, labels, yaws = [], [], [], []
            t0 = time.perf_counter()
            for g in tqdm(keys, desc=f"{vtd} {deg:g} deg {mode}", disable=not progress, leave=False):
                world = {v: _turn(c, deg) for v, c in store.clouds[g].items()}
                pair_yaw = {}
                for i in groups[g]:
                    _, tx, rx = store.sample_clouds[i]
                    key = tuple(sorted((tx, rx)))
                    if key not in pair_yaw:   # as the node: per pair, from its two clouds
                        frame = StreetFrame()
                        if mode == "streets":
                            frame.update([VehicleCloud(world[v], store.fcfg, filtered=True) for v in (tx, rx)])
                        pair_yaw[key] = frame.yaw_deg
                        yaws.append(frame.yaw_deg)
                    back = -pair_yaw[key]
                    a, b = (VehicleCloud(_turn(world[v], back), store.fcfg, filtered=True) for v in (tx, rx))
                    t = _turn(_turn(te["tx_pos"][i], deg), back)
                    r = _turn(_turn(te["rx_pos"][i], deg), back)
                    f = link_features(a, b, t, r, store.fcfg, model.layers, keep_points=False)
                    lab, _ = scatterer_label(_turn(_turn(store.scatterers[i], deg), back), f.box, t, r, store.fcfg)
                    maps.append(f.maps)
                    boxes.append(f.box)
                    labels.append(lab)
            maps, boxes = np.stack(maps), np.stack(boxes)
            pred = model.predict_batched(maps, boxes)
            m = scar_metrics(pred, np.stack(labels), boxes)
            err = [abs((y - deg + 45.0) % 90.0 - 45.0) for y in yaws] if mode == "streets" else []
            out[f"{deg:g}/{mode}"] = {
                "angle_deg": deg, "mode": mode, "samples": m["samples"], "p_cla": m["p_cla"],
                # the all-zero predictor's P_cla on the same label (its zero cells' share of all cells)
                "p_cla_all_zero": 1.0 - m["label_nonzero_fraction"], "recall": m["recall"],
                "false_alarm": m["false_alarm"], "p_reg": m["p_reg"], "p_reg_count": m["p_reg_count"],
                "scatterers_per_link_pred": float(np.rint(pred * (
                    (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]) / 100.0)[:, None, None]).sum() / len(pred)),
                "scatterers_per_link_label": float(np.rint(np.stack(labels) * (
                    (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]) / 100.0)[:, None, None]).sum() / len(pred)),
                "frame_error_deg_max": max(err) if err else None,
                "frame_error_deg_median": float(np.median(err)) if err else None,
                "seconds": time.perf_counter() - t0}
    return out


def table(res: dict) -> str:
    rows = ["| VTD | turn | grid | P_cla (all-zero) | recall | false alarms | P_reg | scatterers a link (label) | "
            "frame error max (deg) | samples |", "|---|---|---|---|---|---|---|---|---|---|"]
    for vtd, r in res.items():
        for v in r.values():
            fe = "" if v["frame_error_deg_max"] is None else f"{v['frame_error_deg_max']:.3f}"
            zero = f" ({100 * v['p_cla_all_zero']:.1f} %)" if "p_cla_all_zero" in v else ""
            rows.append(f"| {vtd} | {v['angle_deg']:g}° | {v['mode']} | {100 * v['p_cla']:.1f} %{zero} | "
                        f"{100 * v['recall']:.1f} % | {100 * v['false_alarm']:.2f} % | {100 * v['p_reg']:.1f} % | "
                        f"{v['scatterers_per_link_pred']:.2f} ({v['scatterers_per_link_label']:.2f}) | {fe} | "
                        f"{v['samples']} |")
    return "\n".join(rows)


def figure(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for (vtd, r), col in zip(res.items(), ("tab:blue", "tab:orange", "tab:green")):
        for mode, ls in (("off", "--"), ("streets", "-")):
            pts = sorted((v["angle_deg"], v) for v in r.values() if v["mode"] == mode or v["angle_deg"] == 0)
            ang = [a for a, _ in pts]
            axes[0].plot(ang, [100 * v["recall"] for _, v in pts], ls, color=col, marker="o", label=f"{vtd}, grid {mode}")
            axes[1].plot(ang, [100 * v["p_reg"] for _, v in pts], ls, color=col, marker="o", label=f"{vtd}, grid {mode}")
    for ax, t in zip(axes, ("recall of non-zero cells (%)", "P_reg (%)")):
        ax.set_xlabel("world turned by (degrees)")
        ax.set_title(t)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("shipped ScaR on held-out test worlds turned about z: world grid (off) vs street-aligned grid")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--vtds", default="high,medium,low")
    ap.add_argument("--angles", default="0,10,22.5,37,45")
    ap.add_argument("--every", type=int, default=1, help="every k-th snapshot (default: all)")
    ap.add_argument("--model", default=None)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--png", type=Path)
    ap.add_argument("--replot", type=Path, metavar="JSON", help="only draw --png from a JSON this script wrote")
    a = ap.parse_args(argv)
    if a.replot:
        figure(json.loads(a.replot.read_text())["results"], a.png)
        return 0
    from somv2v.scar import features_kernel, raylaunch, specular, street_frame
    from somv2v.scar.infer import ScarModel
    features_kernel.warm_up()
    specular.warm_up()
    raylaunch.warm_up()
    street_frame.warm_up()
    model = ScarModel.load(a.model, threads=2)
    angles = [float(x) for x in a.angles.split(",")]
    res = {}
    for vtd in a.vtds.split(","):
        res[vtd] = run(a.data, a.split, vtd, angles, a.every, model)
        print(table({vtd: res[vtd]}), flush=True)
    print()
    print(table(res))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"data": str(a.data), "split": a.split, "every": a.every,
                                      "model": a.model or "shipped", "results": res}, indent=1))
    if a.png:
        a.png.parent.mkdir(parents=True, exist_ok=True)
        figure(res, a.png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
