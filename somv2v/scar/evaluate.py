"""`somv2v evaluate`: ScaR metrics per VTD on a held-out split, with baselines (issue 10, item 6).

Runs on ONNX Runtime (no torch). Per VTD, and per scene when the dataset has several, for
all links, the moving ones and the static ones (Tx and Rx both below 0.1 m/s, from the
stored antenna velocities), it reports P_cla with the Fig. 10 breakdown under both
non-zero rules (round(xi * area) >= 1, and the paper's xi > 0), recall and false-alarm rate
of the non-zero cells, P_reg in density units (the paper's) and in counts, and P_reg_all
(``somv2v.scar.metrics``). Predictors:
- the model, fed the feature layers its metadata names (``somv2v.scar.features``; a layer
  that needs the LiDAR points gets them regenerated, ``somv2v.scar.augment.CloudSource``);
- ``all-zero``: no scatterer anywhere (what P_cla gets for free from sparsity);
- ``lidar-occupancy``: scatterers wherever the LiDAR has points, at one density: the one
  the model's metadata records from its training split (``occupancy_baseline_density``);
  for older models, fitted on this dataset's train split; omitted, and said so, when
  neither exists (a dataset with only a test split and an old model).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from somv2v.errors import DatasetError
from somv2v.scar.data import ARRAYS, load_split, reverse_links, select, static_links
from somv2v.scar.features import POINT_LAYERS, stack_layers
from somv2v.scar.infer import DEFAULT_MODEL, ScarModel
from somv2v.scar.metrics import occupancy_density, occupancy_predictor, scar_metrics
from somv2v.world.dataset import is_multiscene, read_manifest, read_scenes

PREDICTORS = ("model", "lidar-occupancy", "all-zero")
SUBSETS = ("moving", "static")


def model_name(model: ScarModel) -> str:
    """The model as the table names it: file, variant, head and extra layers."""
    cfg = model.metadata.get("config")
    desc = []
    if isinstance(cfg, dict):
        desc.append(str(cfg.get("name", "?")))
        if cfg.get("head", "relu") != "relu":
            desc.append(f"head {cfg['head']}")
    if model.layers:
        desc.append("layers " + "+".join(model.layers))
    from somv2v.scar.round_counts import is_rounded
    if is_rounded(model.metadata):
        desc.append("counts rounded")
    name = model.path.name + (" shipped default" if model.path.resolve() == DEFAULT_MODEL.resolve() else "")
    return name + (f" [{', '.join(desc)}]" if desc else "")


def _occupancy_density(model: ScarModel, data_root: Path, vtds: list[str]) -> tuple[float | None, str]:
    d = model.metadata.get("occupancy_baseline_density")
    if isinstance(d, (int, float)):
        return float(d), "model metadata"
    try:
        tr = load_split(data_root, vtds, "train", keys=("features", "labels"))
    except DatasetError:
        return None, "none: the model has no occupancy_baseline_density and the dataset no train split"
    return occupancy_density(tr["features"], tr["labels"]), "this dataset's train split"


def _block(preds: dict, te: dict) -> dict:
    return {k: (None if p is None else scar_metrics(p, te["labels"], te["boxes"])) for k, p in preds.items()}


def _with_subsets(preds: dict, te: dict) -> dict:
    row = _block(preds, te)
    st = static_links(te)
    row["subsets"] = {}
    for name, m in (("moving", ~st), ("static", st)):
        sub = select(te, m)
        row["subsets"][name] = _block({k: (None if p is None else p[m]) for k, p in preds.items()}, sub) \
            if m.any() else None
    return row


def model_inputs(model: ScarModel, data_root: Path, vtd: str, te: dict) -> np.ndarray:
    """The maps [N, C, 80, 80] that ``model`` takes for the samples ``te`` of one VTD: the stored
    paper maps plus the layers its metadata names (a layer that needs the LiDAR points gets them
    regenerated: the shards hold none)."""
    pts = around = None
    if any(x in POINT_LAYERS for x in model.layers):
        from somv2v.scar.augment import PointStore
        store = PointStore.build(data_root, [vtd], te)
        pts = [store.valid(i) for i in range(len(te["labels"]))]
        around = [store.around(i) for i in range(len(te["labels"]))]
    return stack_layers(te["features"], te["boxes"], te["tx_pos"], te["rx_pos"], model.layers, pts, around)


def evaluate(model_path, data_root: Path, vtds: list[str], split: str = "test", threads: int | None = None,
             examples: dict | None = None, reverse: str = "keep") -> dict:
    """Metrics per VTD. With ``examples`` (a dict), also fills it with one link per VTD for the
    figures: the link with the most label cells in the middle snapshot of the split."""
    model = ScarModel.load(model_path, threads=threads)
    dens, dens_src = _occupancy_density(model, data_root, vtds)
    occ = None if dens is None else occupancy_predictor(dens)
    # Held-out layouts (val/test scenes: never trained on), pooled apart from the training scenes'
    # own held-out blocks (layouts the model has seen).
    held = ([sc["name"] for sc in read_scenes(data_root) if sc["role"] != "train"]
            if is_multiscene(data_root) else None)
    rows = {}
    for vtd in vtds:
        man = read_manifest(data_root, vtd)
        te = load_split(data_root, [vtd], split, keys=ARRAYS)
        te, rstats = reverse_links(te, reverse)
        if len(te["labels"]) == 0:
            raise DatasetError(f"{data_root}/{vtd}: the {split} split is empty")
        x = model_inputs(model, data_root, vtd, te)
        pred = model.predict_batched(x, te["boxes"])
        preds = {"model": pred, "lidar-occupancy": None if occ is None else occ(te["features"]),
                 "all-zero": np.zeros_like(te["labels"])}
        if examples is not None:
            snaps = np.unique(te["snapshot"])
            rows_mid = np.flatnonzero(te["snapshot"] == snaps[len(snaps) // 2])
            i = int(rows_mid[np.argmax((te["labels"][rows_mid] > 0).sum((1, 2)))])
            examples[vtd] = {"features": x[i], "label": te["labels"][i], "pred": pred[i], "box": te["boxes"][i],
                             "tx": te["tx_pos"][i], "rx": te["rx_pos"][i], "snapshot": int(te["snapshot"][i]),
                             "link": man["links"][int(te["link"][i])]}
        row = _with_subsets(preds, te)
        if held is not None:
            row["layouts"] = {}
            for name, m in (("held-out", np.isin(te["scene"], held)), ("seen", ~np.isin(te["scene"], held))):
                row["layouts"][name] = _with_subsets({k: (None if p is None else p[m]) for k, p in preds.items()},
                                                     select(te, m)) if m.any() else None
        scenes = sorted(set(te["scene"]))
        if len(scenes) > 1 or scenes != [""]:
            row["scenes"] = {}
            for sc in scenes:
                m = te["scene"] == sc
                row["scenes"][sc] = _with_subsets({k: (None if p is None else p[m]) for k, p in preds.items()},
                                                  select(te, m))
        row.update({"lidar_occupancy_density": dens, "test_snapshots": int(len(np.unique(te["snapshot"]))),
                    "label_paths": man["config"].get("scat_paths", "all"), "reverse_links": reverse,
                    "reverse_stats": rstats})
        rows[vtd] = row
    return {"model": str(model.path), "model_name": model_name(model), "split": split, "data": str(data_root),
            "vtd": rows, "model_metadata": model.metadata, "lidar_occupancy_density_from": dens_src}


HEADER = (f"{'VTD':<7}{'links':<8}{'predictor':<16}{'P_cla':>7}{'0_0':>6}{'nz_nz':>6}{'nz_0':>6}{'0_nz':>6}"
          f"{'recall':>7}{'FA':>6}{'|':>2}{'P_cla>0':>8}{'rec>0':>6}{'FA>0':>6}{'|':>2}"
          f"{'P_reg':>7}{'P_regN':>7}{'P_reg_all':>10}{'samples':>8}")


def _pct(v, w=6, d=1):
    return f"{'-':>{w}}" if v is None or not np.isfinite(v) else f"{100 * v:{w}.{d}f}"


def _line(vtd: str, links: str, name: str, m: dict) -> str:
    b, z = m["breakdown"], m["gt0"]
    return (f"{vtd:<7}{links:<8}{name:<16}{_pct(m['p_cla'], 7)}{_pct(b['0_0'])}{_pct(b['nz_nz'])}{_pct(b['nz_0'])}"
            f"{_pct(b['0_nz'])}{_pct(m['recall'], 7)}{_pct(m['false_alarm'])}{'|':>2}{_pct(z['p_cla'], 8)}"
            f"{_pct(z['recall'])}{_pct(z['false_alarm'])}{'|':>2}{_pct(m['p_reg'], 7)}{_pct(m['p_reg_count'], 7)}"
            f"{_pct(m['p_reg_all'], 10)}{m['samples']:>8}")


def _rows(vtd: str, row: dict) -> list[str]:
    out = []
    for links, block in (("all", row), *((s, row["subsets"][s]) for s in SUBSETS)):
        if block is None:
            out.append(f"{vtd:<7}{links:<8}(no samples)")
            continue
        for name in PREDICTORS:
            if block[name] is not None:
                out.append(_line(vtd, links, name, block[name]))
    return out


def format_table(res: dict) -> str:
    lines = [f"ScaR {res.get('model_name', res['model'])} on the {res['split']} split of {res['data']}",
             "percent of cells; non-zero = round(xi * cell area) >= 1 (left), xi > 0 (paper, middle); "
             "FA = false alarms among label-zero cells; P_regN = P_reg in counts",
             HEADER]
    for vtd, r in res["vtd"].items():
        lines += _rows(vtd, r)
    for vtd, r in res["vtd"].items():
        for name, block in (r.get("layouts") or {}).items():
            if block is not None:
                lines.append(f"-- {name} layouts ({'scenes never trained on' if name == 'held-out' else 'test blocks of the training scenes'}), {vtd} VTD")
                lines += _rows(vtd, block)
    for vtd, r in res["vtd"].items():
        for sc, block in r.get("scenes", {}).items():
            lines.append(f"-- scene {sc or '(unnamed)'}, {vtd} VTD")
            lines += _rows(vtd, block)
    lines.append(f"lidar-occupancy density: {res.get('lidar_occupancy_density_from', '?')}")
    return "\n".join(lines)


def write_json(res: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=1))
