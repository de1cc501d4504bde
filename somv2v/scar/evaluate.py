"""`somv2v evaluate`: P_cla / P_reg per VTD on the held-out test split, with baselines.

Runs on ONNX Runtime (no torch). The baselines, fitted on the training split only:
- ``all-zero``: predicts no scatterer anywhere (what P_cla gets for free from sparsity);
- ``lidar-occupancy``: scatterers wherever the LiDAR has points, at the training set's mean
  density of such cells (``somv2v.scar.metrics.occupancy_baseline``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError
from somv2v.scar.infer import ScarModel
from somv2v.scar.metrics import occupancy_baseline, scar_metrics
from somv2v.world.dataset import load_samples, read_manifest


def evaluate(model_path, data_root: Path, vtds: list[str], split: str = "test", threads: int | None = None,
             examples: dict | None = None) -> dict:
    """Metrics per VTD. With ``examples`` (a dict), also fills it with one link per VTD for the
    figures: the link with the most label cells in the middle snapshot of the split."""
    model = ScarModel.load(model_path, threads=threads)
    rows = {}
    for vtd in vtds:
        man = read_manifest(data_root, vtd)
        te = load_samples(data_root, vtd, split, keys=("features", "labels", "boxes", "tx_pos", "rx_pos"))
        tr = load_samples(data_root, vtd, "train", keys=("features", "labels"))
        if len(te["labels"]) == 0:
            raise DatasetError(f"{data_root}/{vtd}: the {split} split is empty")
        x = te["features"].astype(np.float32)
        pred = model.predict_batched(x, te["boxes"])
        base, dens = occupancy_baseline(tr["features"], tr["labels"])
        if examples is not None:
            snaps = np.unique(te["snapshot"])
            rows_mid = np.flatnonzero(te["snapshot"] == snaps[len(snaps) // 2])
            i = int(rows_mid[np.argmax((te["labels"][rows_mid] > 0).sum((1, 2)))])
            examples[vtd] = {"features": x[i], "label": te["labels"][i], "pred": pred[i], "box": te["boxes"][i],
                             "tx": te["tx_pos"][i], "rx": te["rx_pos"][i], "snapshot": int(te["snapshot"][i]),
                             "link": man["links"][int(te["link"][i])]}
        rows[vtd] = {
            "model": scar_metrics(pred, te["labels"], te["boxes"]),
            "all-zero": scar_metrics(np.zeros_like(te["labels"]), te["labels"], te["boxes"]),
            "lidar-occupancy": scar_metrics(base(x), te["labels"], te["boxes"]),
            "lidar_occupancy_density": dens,
            "test_snapshots": int(len(np.unique(te["snapshot"]))),
            "label_paths": man["config"].get("scat_paths", "all"),
        }
    return {"model": str(model_path), "split": split, "data": str(data_root), "vtd": rows,
            "model_metadata": model.metadata}


def format_table(res: dict) -> str:
    lines = [f"ScaR on the {res['split']} split of {res['data']} ({res['model']})",
             f"{'VTD':<7}{'predictor':<17}{'P_cla':>7}{'0_0':>7}{'nz_nz':>7}{'nz_0':>7}{'0_nz':>7}"
             f"{'P_reg':>8}{'P_reg_all':>10}{'samples':>9}"]
    for vtd, r in res["vtd"].items():
        for name in ("model", "lidar-occupancy", "all-zero"):
            m = r[name]
            b = m["breakdown"]
            lines.append(f"{vtd:<7}{name:<17}{100 * m['p_cla']:6.1f}%{100 * b['0_0']:6.1f}%{100 * b['nz_nz']:6.1f}%"
                         f"{100 * b['nz_0']:6.1f}%{100 * b['0_nz']:6.1f}%{100 * m['p_reg']:7.1f}%"
                         f"{100 * m['p_reg_all']:9.1f}%{m['samples']:>9}")
    return "\n".join(lines)


def write_json(res: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=1))
