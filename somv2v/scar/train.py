"""Training the ScaR SegNet (paper Table III): batch 32, Adam, lr 1e-3 halved at epochs 40
and 80 of 100, MSE loss.

The regression target is either the label density (``target="density"``, the paper's) or the
scatterer count per label cell (``target="count"`` = density x cell area). Why counts: the
cell area varies ~400x between a 5 m and a 150 m link, so densities of the same single
scatterer span 0.01 to 3 per m^2 and the MSE is ruled by the few shortest links. The ONNX
model records its target in its metadata, and ``ScarModel.predict`` divides counts by the
cell area of each link's box, so every consumer still receives densities.

A shorter schedule (for CPU) keeps the same shape: the halvings sit at 40 % and 80 % of the
epochs. The loss is the MSE of the densities times ``loss_scale`` (a constant, so the
minimiser is the same; it only keeps the tiny densities, ~1e-2 per m^2, away from float
round-off in the loss). Checkpoints (last and best on the validation split) are written
atomically every epoch; ``resume`` continues from the last one, RNG state included.

Issue 10 options (each recorded in the checkpoint and the ONNX metadata):
- ``layers``: extra input layers (``somv2v.scar.features``), computed per batch from the
  stored maps, boxes and antennas by the same code the live node runs;
- ``head`` and ``loss``: ``relu`` + MSE is the paper's; ``softplus`` / ``linear`` heads keep a
  gradient on every cell; ``occ-count`` trains an occupancy logit (``occ_loss``: focal or
  BCE) and, on the label-positive cells only, a count (``count_loss``: Poisson or L1);
- ``select``: which validation figure picks ``best.pt``: ``loss``, or P_reg / P_cla /
  P_reg_all / P_reg in counts of the validation split, or (``heldout_p_reg`` /
  ``heldout_p_cla``) P_reg / P_cla of the held-out validation scenes alone (a multi-scene
  dataset's scenes of role ``val``: layouts no training sample comes from; the pooled
  validation split also holds the training scenes' own validation blocks). The test split
  is never read. Whatever ``select`` says, ``best_by/<criterion>.pt`` keeps the best
  checkpoint under every criterion, so one run gives the selection ablation at no extra cost;
- ``reverse``: drop or merge the reverse-link twins (``somv2v.scar.data.reverse_links``),
  on the training and the validation split alike;
- ``frozen_stride``: keep every k-th snapshot of each frozen stretch (all vehicles standing);
- ``point_aug``: point-level augmentation (``somv2v.scar.augment``), on LiDAR clouds
  regenerated from the dataset's scenario (the shards do not store points);
- ``weight_decay``: Adam's L2 regularisation;
- ``ema``: an exponential moving average of the weights (and BatchNorm statistics), updated every
  step (``torch.optim.swa_utils.AveragedModel``): validation, ``best.pt`` and ``best_by/`` hold the
  averaged model; ``raw_best.pt`` keeps the trained weights' own best (by the validation loss), so
  one run compares the two on the same data and seed.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from somv2v.errors import ModelError
from somv2v.scar import data as scar_data
from somv2v.scar.features import FEATURE_LAYERS, POINT_LAYERS, check_layers, label_cell_area, stack_layers
from somv2v.scar.infer import TARGETS
from somv2v.scar.metrics import occupancy_density, scar_metrics
from somv2v.scar.segnet import HEADS, VARIANTS, build, variant_config

LOSSES = ("mse", "l1", "poisson")  # single-map heads
OCC_LOSSES = ("focal", "bce")
COUNT_LOSSES = ("poisson", "l1")
COUNT_WEIGHTS = ("cells", "density")  # occ-count head: how the label-positive cells weigh in the count loss
# the density weights' cap, in medians: on the reference dataset 1 % of the training links weigh 18-131
# medians, and one of them would take a batch of 32 alone
DENSITY_WEIGHT_MAX = 20.0
SELECT = ("loss", "p_reg", "p_cla", "p_reg_all", "p_reg_count", "heldout_p_reg", "heldout_p_cla")
HELDOUT_SELECT = ("heldout_p_reg", "heldout_p_cla")  # need validation scenes that no training sample comes from


@dataclass
class TrainConfig:
    variant: str = "w8-d10"
    vtds: list = field(default_factory=lambda: ["high", "medium", "low"])
    epochs: int = 100
    batch: int = 32
    lr: float = 1e-3
    milestones: list | None = None  # default: 40 % and 80 % of the epochs (Table III: 40, 80)
    gamma: float = 0.5
    loss_scale: float = 100.0  # for target="density"; counts are O(1) and use 1
    target: str = "density"  # "density" (paper) or "count" (scatterers per label cell)
    augment: bool = False  # random flips / transposes of maps and label together (see dihedral_augment)
    stride: int = 1  # use every stride-th training snapshot (neighbours are near-duplicates)
    seed: int = 0
    device: str = "auto"
    threads: int = 0  # 0: torch's default
    layers: list = field(default_factory=list)  # extra feature layers (features.FEATURE_LAYERS)
    head: str = "relu"  # segnet.HEADS
    loss: str = "mse"  # single-map heads: mse, l1, poisson
    occ_loss: str = "focal"  # occ-count head: focal or bce on the occupancy logit
    focal_gamma: float = 2.0
    count_loss: str = "poisson"  # occ-count head, on the label-positive cells: poisson or l1
    # occ-count head: "cells" weighs every positive cell alike; "density" weighs a sample's cells by
    # 1 / its label cell area, so that the count loss is P_reg's own error (densities: a short link's
    # cell weighs up to ~400x a long one's) rather than an error in counts
    count_weight: str = "cells"
    # occ-count head: the same choice for the label-positive cells in the occupancy loss ("density":
    # a missed cell costs P_reg its density, so a short link's positives weigh more; negatives weigh 1)
    occ_weight: str = "cells"
    occ_threshold: float = 0.5
    select: str = "loss"  # what picks best.pt on the validation split (SELECT)
    reverse: str = "keep"  # reverse-link twins: keep, drop, max, mean (data.REVERSE)
    frozen_stride: int = 1  # keep every k-th snapshot of a frozen stretch
    weight_decay: float = 0.0
    point_aug: dict = field(default_factory=dict)  # augment.PointAugment fields; empty: off
    teachers: list = field(default_factory=list)  # occ-count checkpoints: their mean occupancy is a soft target
    distill: float = 0.0  # the soft target's weight in the occupancy BCE (0: the label alone)
    ema: float = 0.0  # decay of the weights' moving average per step (0: off; 0.999: ~1000 steps)

    def check(self) -> None:
        """Refuse settings that cannot train, by name."""
        if self.target not in TARGETS:
            raise ModelError(f"unknown target {self.target!r} (have {', '.join(TARGETS)})")
        if self.variant not in VARIANTS:
            raise ModelError(f"unknown configuration {self.variant!r} (have {', '.join(VARIANTS)})")
        for name, v, have in (("head", self.head, HEADS), ("loss", self.loss, LOSSES),
                              ("occ_loss", self.occ_loss, OCC_LOSSES), ("count_loss", self.count_loss, COUNT_LOSSES),
                              ("count_weight", self.count_weight, COUNT_WEIGHTS),
                              ("occ_weight", self.occ_weight, COUNT_WEIGHTS),
                              ("select", self.select, SELECT), ("reverse", self.reverse, scar_data.REVERSE)):
            if v not in have:
                raise ModelError(f"unknown {name} {v!r} (have {', '.join(have)})")
        check_layers(self.layers)
        if self.head == "occ-count" and self.target != "count":
            raise ModelError("the occ-count head predicts scatterer counts: use --target count")
        if self.loss == "poisson" and self.head == "linear":
            raise ModelError("the Poisson loss needs a non-negative output: use the relu or softplus head")
        weighted = [f"--{k.replace('_', '-')}" for k in ("count_weight", "occ_weight") if getattr(self, k) != "cells"]
        if weighted and self.head != "occ-count":
            raise ModelError(f"{' / '.join(weighted)}: only the occ-count head has a count and an occupancy loss")
        if weighted and self.point_aug:
            raise ModelError(f"{' / '.join(weighted)} density with --point-aug: the box jitter changes the cell "
                             "areas that the weights come from")
        if not 0 < self.occ_threshold < 1:
            raise ModelError(f"occ_threshold {self.occ_threshold}: should be in (0, 1)")
        if self.frozen_stride < 1:
            raise ModelError("frozen_stride should be >= 1")
        if not 0 <= self.distill < 1:
            raise ModelError(f"distill {self.distill}: should be in [0, 1)")
        if not 0 <= self.ema < 1:
            raise ModelError(f"ema {self.ema}: should be in [0, 1) (0: off)")
        if self.teachers or self.distill:
            if not (self.teachers and self.distill):
                raise ModelError("distillation needs both teachers and a weight (--teacher CKPT --distill W)")
            if self.head != "occ-count" or self.occ_loss != "bce":
                raise ModelError("--teacher: the student needs the occ-count head with --occ-loss bce "
                                 "(the soft target is an occupancy probability)")
            if self.point_aug:
                raise ModelError("--teacher with --point-aug: the teachers score the stored samples, not the "
                                 "augmented clouds")

    def resolved_milestones(self) -> list[int]:
        if self.milestones:
            return list(self.milestones)
        return [max(1, round(0.4 * self.epochs)), max(1, round(0.8 * self.epochs))]


def load_split(root: Path, vtds: list[str], split: str, stride: int = 1, opened: list | None = None) -> dict:
    """One split over ``vtds`` (``somv2v.scar.data.load_split``: arrays, antennas, scenes)."""
    return scar_data.load_split(root, vtds, split, stride, opened=opened)


def prepare_split(root: Path, cfg: "TrainConfig", split: str, opened: list | None = None) -> tuple[dict, dict]:
    """A split as training uses it: reverse twins and frozen stretches handled. Returns (data, stats)."""
    d = load_split(root, cfg.vtds, split, cfg.stride, opened)
    n0 = len(d["labels"])
    d, rstats = scar_data.reverse_links(d, cfg.reverse)
    d, frozen_dropped = scar_data.thin_frozen(d, cfg.frozen_stride)
    return d, {"loaded": n0, "reverse": rstats, "frozen_dropped": frozen_dropped, "samples": len(d["labels"])}


def layer_channels(layers) -> dict[str, list[int]]:
    """Input channel indices of each extra layer (after the paper's 3)."""
    out, c = {}, 3
    for x in check_layers(layers):
        out[x] = list(range(c, c + FEATURE_LAYERS[x]))
        c += FEATURE_LAYERS[x]
    return out


def inputs(split: dict, idx, layers, points=None) -> np.ndarray:
    """The network input of samples ``idx``: stored maps plus the extra layers, float32.

    ``points`` (an ``augment.PointStore`` of the split) gives the clouds the point layers need;
    it keeps each sample's extra layers once computed (they are deterministic), so an epoch after
    the first does not march the specular rays again.
    """
    if points is None or not any(x in POINT_LAYERS for x in layers):
        return stack_layers(split["features"][idx], split["boxes"][idx], split["tx_pos"][idx], split["rx_pos"][idx],
                            layers, None)
    idx = np.atleast_1d(idx)
    maps3 = np.asarray(split["features"][idx], np.float32)
    extra = np.stack([points.extra_layers(int(i), tuple(layers)) for i in idx])
    return np.concatenate([maps3, extra], axis=1)


def target_counts(split: dict) -> np.ndarray:
    """Scatterers per label cell (density x cell area), float32 [N, s, s]."""
    area = label_cell_area(split["boxes"], split["labels"].shape[-1])
    return (split["labels"] * area[:, None, None]).astype(np.float32)


def dihedral_augment(x, y, rng: np.random.Generator, swap=()):
    """Per sample, a random element of the square's symmetry group on maps [B,C,g,g] and label [B,s,s].

    Valid because every feature is a per-cell function of the geometry in the box frame: mirroring
    the world along x or y, or swapping the axes, mirrors or transposes the maps and the label in
    the same way (the cell area, and with it every density, is unchanged). ``swap`` lists channel
    pairs that trade places when the axes swap (the cell width and height of ``cell_size``).
    """
    ops = rng.random((3, len(x))) < 0.5
    x, y = x.clone(), y.clone()
    for k, (dx, dy) in enumerate(((-2, -2), (-1, -1))):
        m = torch.from_numpy(ops[k]).to(x.device)
        if m.any():
            x[m] = x[m].flip(dx)
            y[m] = y[m].flip(dy)
    m = torch.from_numpy(ops[2]).to(x.device)
    if m.any():
        xt = x[m].transpose(-2, -1)
        for a, b in swap:
            xt[:, [a, b]] = xt[:, [b, a]]
        x[m] = xt
        y[m] = y[m].transpose(-2, -1)
    return x, y


def sample_weights(cfg: "TrainConfig", split: dict) -> np.ndarray | None:
    """Each sample's weight for its positive cells in the occ-count head's losses [N] (None: every cell
    alike): with ``count_weight`` or ``occ_weight`` "density", the split's median label cell area over
    the sample's own, so a cell's count error (or its miss) weighs as its density does in P_reg (the
    count loss normalises by the weights' sum: the median only keeps them near 1)."""
    if cfg.count_weight == "cells" and cfg.occ_weight == "cells":
        return None
    area = label_cell_area(split["boxes"], split["labels"].shape[-1]).astype(np.float64)
    return np.minimum(np.median(area) / area, DENSITY_WEIGHT_MAX).astype(np.float32)


def _save_atomic(obj, path: Path):
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def make_loss(cfg: "TrainConfig"):
    """loss(train_output, target[, soft[, weight]]) -> scalar tensor, for the head and losses of ``cfg``.
    ``soft`` (occ-count, distillation): the teachers' occupancy probability per cell, mixed into the BCE's
    target with weight ``cfg.distill``; the counts stay on the label's positive cells. ``weight``
    (occ-count, [B]): each sample's weight (``sample_weights``) for its positive cells, in the count
    loss (``count_weight``) and the occupancy loss (``occ_weight``); None: all 1."""
    import torch.nn.functional as F

    if cfg.head == "occ-count":
        def occ_count(out, y, soft=None, weight=None):
            logit, cnt = out[:, 0], out[:, 1]
            pos = (y > 0.5).to(out.dtype)  # counts: a non-zero cell holds >= 1 scatterer
            occ = pos if soft is None else (1 - cfg.distill) * pos + cfg.distill * soft
            ce = F.binary_cross_entropy_with_logits(logit, occ, reduction="none")
            if cfg.occ_loss == "focal":
                p = torch.sigmoid(logit)
                pt = p * pos + (1 - p) * (1 - pos)
                ce = ce * (1 - pt) ** cfg.focal_gamma
            w = None if weight is None else weight.to(out.dtype)[:, None, None]
            if w is not None and cfg.occ_weight == "density":  # positives weigh w, negatives 1
                ce = ce * (1 + pos * (w - 1))
            wpos = pos if w is None or cfg.count_weight == "cells" else pos * w
            npos = wpos.sum().clamp(min=1e-6 if weight is not None else 1.0)
            if cfg.count_loss == "l1":
                cl = (torch.abs(cnt - y) * wpos).sum() / npos
            else:
                cl = ((cnt - y * torch.log(cnt)) * wpos).sum() / npos  # Poisson NLL, cnt >= 1
            return ce.mean() + cl
        return occ_count
    if cfg.loss == "l1":
        return lambda out, y: torch.abs(out - y).mean()
    if cfg.loss == "poisson":
        return lambda out, y: F.poisson_nll_loss(out, y, log_input=False, full=False, eps=1e-6)
    return lambda out, y: ((out - y) ** 2).mean()


def validate(model, va: dict, y: np.ndarray, dens_label: np.ndarray, cfg: "TrainConfig", device, loss_fn, scale,
             batch=256, points=None, heldout: np.ndarray | None = None, weights: np.ndarray | None = None) -> dict:
    """Validation loss (``weights``: each sample's in the count loss) and the metrics of the predictions
    (densities) on the validation split;
    with ``heldout`` (a mask of the samples from held-out validation scenes), also P_reg, P_cla,
    recall and false alarms of those samples alone (``val_heldout_*``)."""
    model.eval()
    tot, nb, preds = 0.0, 0, []
    with torch.no_grad():
        for i in range(0, len(y), batch):
            idx = np.arange(i, min(i + batch, len(y)))
            xb = torch.from_numpy(inputs(va, idx, cfg.layers, points)).to(device)
            yb = torch.from_numpy(y[idx]).to(device)
            out = model.train_output(xb)
            wb = None if weights is None else torch.from_numpy(weights[idx]).to(device)
            tot += float(loss_fn(out, yb) if wb is None else loss_fn(out, yb, None, wb)) * scale * len(idx)
            nb += len(idx)
            preds.append(model.predict_from(out).cpu().numpy())
    pred = np.concatenate(preds).astype(np.float64)
    if cfg.target == "count":
        pred = pred / label_cell_area(va["boxes"], pred.shape[-1])[:, None, None]
    m = scar_metrics(pred, dens_label, va["boxes"])
    row = {"val_loss": tot / max(nb, 1), "val_p_reg": m["p_reg"], "val_p_cla": m["p_cla"],
           "val_p_reg_all": m["p_reg_all"], "val_p_reg_count": m["p_reg_count"], "val_recall": m["recall"],
           "val_false_alarm": m["false_alarm"]}
    if heldout is not None and heldout.any():
        h = scar_metrics(pred[heldout], dens_label[heldout], va["boxes"][heldout])
        row.update({f"val_heldout_{k}": h[k] for k in ("p_reg", "p_cla", "recall", "false_alarm")})
        row["val_heldout_samples"] = int(heldout.sum())
    return row


def batched_outputs(model, split: dict, layers, fn, batch: int = 256, points=None) -> np.ndarray:
    """``fn(train_output)`` (a numpy array) for every sample of ``split``, in batches, without gradients.

    ``points`` (an ``augment.PointStore`` of ``split``) where a layer needs the LiDAR points."""
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(split["labels"]), batch):
            idx = np.arange(i, min(i + batch, len(split["labels"])))
            out.append(fn(model.train_output(torch.from_numpy(inputs(split, idx, layers, points)))))
    return np.concatenate(out)


def heldout_mask(data_root: Path, va: dict) -> np.ndarray | None:
    """Samples of ``va`` from scenes whose role is not ``train`` (None for a single-scene dataset)."""
    from somv2v.world.dataset import is_multiscene, read_scenes
    if not is_multiscene(data_root):
        return None
    return np.isin(va["scene"], [sc["name"] for sc in read_scenes(data_root) if sc["role"] != "train"])


def _criterion(row: dict, select: str) -> float:
    """Larger is better: -loss, or the validation metric (NaN counts as worst)."""
    v = -row["val_loss"] if select == "loss" else row.get(f"val_{select}", np.nan)
    return float(v) if np.isfinite(v) else -np.inf


def data_fingerprint(root: Path, shards: list) -> str:
    """The train and val shards a run read, by path under the dataset root and size: a resume on another
    dataset (or a rebuilt one with other shards) is refused. `train --data B --resume` of a run begun on A
    trained its later epochs on B and chose best.pt across two validation sets (a review). The root itself may
    move."""
    import hashlib
    h = hashlib.sha256()
    for p in sorted(f"{os.path.relpath(p, root)}:{os.path.getsize(p)}" for p in shards):
        h.update(p.encode() + b"\n")
    return h.hexdigest()


def _same_settings(saved: dict, cfg: "TrainConfig") -> bool:
    # runs saved before an option existed trained with its default
    full = {**asdict(TrainConfig()), **saved}
    return json.loads(json.dumps(full)) == json.loads(json.dumps(asdict(cfg)))


def train(cfg: TrainConfig, data_root: Path, out_dir: Path, resume: bool = False, progress: bool = True,
          opened: list | None = None) -> Path:
    """Train; returns best.pt. ``opened`` collects the shards read (train and val only)."""
    from tqdm import tqdm

    cfg.check()
    if not resume and (out_dir / "last.pt").is_file():
        # it started over and wrote over the run there, an hour of training, without a word (a review): as
        # `ros2 bag record -o` refuses an existing output, a run is replaced only when the user removes it
        raise ModelError(f"{out_dir}: holds a training run (last.pt); pass --resume to go on with it, or give "
                         "another --out (or remove it to start over)")
    for t in cfg.teachers:  # before the minutes of data preparation, not after
        if not Path(t).is_file():
            raise ModelError(f"--teacher {t}: no such checkpoint")
    out_dir.mkdir(parents=True, exist_ok=True)
    device = torch.device("cuda" if cfg.device == "auto" and torch.cuda.is_available() else
                          ("cpu" if cfg.device == "auto" else cfg.device))
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    read = [] if opened is None else opened
    first = len(read)
    tr, tr_stats = prepare_split(data_root, cfg, "train", read)
    va, va_stats = prepare_split(data_root, cfg, "val", read)
    data_id = data_fingerprint(data_root, read[first:])
    heldout = heldout_mask(data_root, va)
    if cfg.select in HELDOUT_SELECT and (heldout is None or not heldout.any()):
        raise ModelError(f"--select {cfg.select}: {data_root} has no held-out validation scenes "
                         "(a multi-scene dataset with scenes of role val)")
    occ_dens = occupancy_density(tr["features"], tr["labels"])
    va_density = va["labels"].astype(np.float64)
    scale = cfg.loss_scale
    if cfg.target == "count":
        tr["labels"], va["labels"] = target_counts(tr), target_counts(va)
        scale = 1.0
    if cfg.loss != "mse" or cfg.head == "occ-count":
        scale = 1.0  # loss_scale only lifts the MSE of tiny densities away from float round-off
    points = va_points = None
    from somv2v.scar.features import AROUND_LAYERS
    if cfg.point_aug and any(x in AROUND_LAYERS for x in cfg.layers):
        # point augmentation transforms the VR's points only: sbr_wide would silently lose what it is for
        raise ModelError(f"--point-aug with the {'/'.join(x for x in cfg.layers if x in AROUND_LAYERS)} layer: "
                         "not supported (it needs the whole clouds, which point augmentation does not transform)")
    if cfg.point_aug or any(x in POINT_LAYERS for x in cfg.layers):  # both need the LiDAR points, which the shards do not hold
        from somv2v.scar.augment import PointAugment, PointStore
        aug = PointAugment(**cfg.point_aug) if cfg.point_aug else None
        points = PointStore.build(data_root, cfg.vtds, tr, progress=progress)
        if any(x in POINT_LAYERS for x in cfg.layers):
            va_points = PointStore.build(data_root, cfg.vtds, va, progress=progress)
    model = build(variant_config(cfg.variant, cfg.layers, cfg.head, cfg.occ_threshold)).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ema = None
    if cfg.ema:
        from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
        # use_buffers: BatchNorm's running statistics are averaged too, so the averaged model needs no
        # extra pass over the data to re-estimate them
        ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.ema), use_buffers=True)
    raw_best = -np.inf   # with ema: the trained weights' own best validation loss (raw_best.pt)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=cfg.resolved_milestones(), gamma=cfg.gamma)
    rng = np.random.default_rng(cfg.seed)
    start, history, best, best_row = 0, [], -np.inf, None
    last, best_path = out_dir / "last.pt", out_dir / "best.pt"
    (out_dir / "best_by").mkdir(exist_ok=True)
    # every criterion's best so far (what best_by/<criterion>.pt holds): the selection ablation for free
    has_heldout = heldout is not None and bool(heldout.any())
    best_by = {c: (-np.inf, None) for c in SELECT if has_heldout or c not in HELDOUT_SELECT}
    if resume and last.exists():
        ck = _read_checkpoint(last, device)
        if not _same_settings(ck["train_config"], cfg):
            raise ModelError(f"{last}: was trained with other settings; use another --out or drop --resume")
        if ck.get("data_id", data_id) != data_id:   # (runs saved before the check have none)
            raise ModelError(f"{last}: was trained on other data than {data_root} (other shards or sizes); "
                             "use another --out or drop --resume")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        sched.load_state_dict(ck["sched"])
        start, history = ck["epoch"], ck["history"]
        if ema is not None:
            ema.load_state_dict(ck["ema"])
            raw_best = max((-h["raw_val_loss"] for h in history), default=-np.inf)
        for c in best_by:
            for h in history:  # first epoch wins ties, as when the run was not interrupted
                if _criterion(h, c) > best_by[c][0] or best_by[c][1] is None:
                    best_by[c] = (_criterion(h, c), h)
        if history:
            best, best_row = best_by[cfg.select]
        rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
    if not cfg.point_aug:
        aug = None
    soft = teacher_targets(cfg, tr, points) if cfg.teachers else None
    loss_fn = make_loss(cfg)
    tr_w, va_w = sample_weights(cfg, tr), sample_weights(cfg, va)
    swap = [tuple(layer_channels(cfg.layers)["cell_size"])] if "cell_size" in cfg.layers else []
    n = len(tr["labels"])
    steps = -(-n // cfg.batch)
    for epoch in range(start, cfg.epochs):
        model.train()
        perm = rng.permutation(n)
        t0 = time.perf_counter()
        run = 0.0
        bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not progress, leave=False,
                   mininterval=2)
        for k in bar:
            idx = np.sort(perm[k * cfg.batch:(k + 1) * cfg.batch])
            xn, yn = inputs(tr, idx, cfg.layers, points), tr["labels"][idx]
            if aug is not None:
                xn, yn = points.augment_batch(idx, xn, yn, rng, aug, cfg.layers, cfg.target)
            xb = torch.from_numpy(xn).to(device)
            yb = torch.from_numpy(np.ascontiguousarray(yn, np.float32)).to(device)
            sb = None
            if soft is not None:  # the soft target rides with the label through the flips (one more channel)
                yb = torch.stack([yb, torch.from_numpy(soft[idx]).to(device)], 1)
            if cfg.augment:
                xb, yb = dihedral_augment(xb, yb, rng, swap)
            if soft is not None:
                yb, sb = yb[:, 0], yb[:, 1]
            out = model.train_output(xb)
            wb = None if tr_w is None else torch.from_numpy(tr_w[idx]).to(device)  # flips keep a cell's area
            loss = (loss_fn(out, yb) if sb is None and wb is None else loss_fn(out, yb, sb, wb)) * scale
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if ema is not None:
                ema.update_parameters(model)
            lv = loss.item()
            run = 0.98 * run + 0.02 * lv if k else lv
            if k % 20 == 0:
                # shown at the bar's next refresh: refreshing here drew tqdm's stale count (its iterator updates
                # the count only when it draws), so the bar read 0/N all epoch while the loss moved (a review)
                bar.set_postfix(loss=f"{run:.4f}", lr=f"{sched.get_last_lr()[0]:.1e}", refresh=False)
        sched.step()
        scored = model if ema is None else ema.module   # what validation, best.pt and best_by/ hold

        def score(m):
            return validate(m, va, va["labels"], va_density, cfg, device, loss_fn, scale, points=va_points,
                            heldout=heldout, weights=va_w)

        row = {"epoch": epoch + 1, "train_loss": run, **score(scored), "lr": sched.get_last_lr()[0]}
        if ema is not None:
            row.update({f"raw_{k}": v for k, v in score(model).items()})
        row["seconds"] = time.perf_counter() - t0
        history.append(row)
        if progress:
            print(f"epoch {epoch + 1}/{cfg.epochs}: train {run:.5f}  val {row['val_loss']:.5f}  "
                  f"P_reg {100 * row['val_p_reg']:.1f}%  P_cla {100 * row['val_p_cla']:.2f}%  "
                  f"recall {100 * row['val_recall']:.1f}%  ({row['seconds']:.0f} s)", flush=True)
        bad = [k for k in ("val_loss", "raw_val_loss", "train_loss") if k in row and not np.isfinite(row[k])]
        if bad:   # `--lr 1e12` diverged (val loss inf, P_reg -7e40 %) and was kept as the best checkpoint, rc 0
            # (a CLI probe, 23rd session): nothing of this epoch is saved, best.pt holds an earlier one if any
            raise ModelError(f"epoch {epoch + 1}: the {bad[0].replace('_', ' ')} is {row[bad[0]]}: the training "
                             f"diverged; try a lower --lr (this run: {cfg.lr:g})")
        crit = _criterion(row, cfg.select)
        improved = crit > best or best_row is None
        if improved:
            best, best_row = crit, row
        better = []  # the criteria this epoch is the best under
        for c in best_by:
            v = _criterion(row, c)
            if v > best_by[c][0] or best_by[c][1] is None:
                best_by[c] = (v, row)
                better.append(c)
        ck = {"model": scored.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
              "epoch": epoch + 1, "config": model.config.to_dict(), "train_config": asdict(cfg),
              "history": history, "best_val": best_row["val_loss"], "best_epoch": best_row["epoch"],
              "best_criterion": best, "select": cfg.select, "rng": rng.bit_generator.state,
              "torch_rng": torch.get_rng_state(), "occupancy_baseline_density": occ_dens,
              "samples": {"train": n, "val": len(va["labels"])}, "data": {"train": tr_stats, "val": va_stats},
              "data_id": data_id}
        if improved:
            _save_atomic(ck, best_path)
        for c in better:  # the same checkpoint, labelled with the criterion that picks it (export metadata)
            _save_atomic({**ck, "select": c, "best_criterion": best_by[c][0], "best_val": row["val_loss"],
                          "best_epoch": row["epoch"]}, out_dir / "best_by" / f"{c}.pt")
        if ema is not None:
            if -row["raw_val_loss"] > raw_best:
                raw_best = -row["raw_val_loss"]
                _save_atomic({**ck, "model": model.state_dict(), "select": "raw loss", "best_val": row["raw_val_loss"],
                              "best_criterion": raw_best, "best_epoch": row["epoch"]}, out_dir / "raw_best.pt")
            # resume continues the trained weights and their average
            ck = {**ck, "model": model.state_dict(), "ema": ema.state_dict()}
        _save_atomic(ck, last)
        (out_dir / "history.json").write_text(json.dumps(history, indent=1))
    return best_path


def teacher_targets(cfg: "TrainConfig", tr: dict, points=None) -> np.ndarray:
    """The mean occupancy probability of ``cfg.teachers`` on every training sample, float32 [N, s, s]
    (the stored samples, before any flip: the flips are applied to it with the label). Each teacher
    must have the occ-count head and the student's input layers."""
    out = []
    for path in cfg.teachers:
        teacher, ck = load_checkpoint(Path(path))
        if teacher.config.head != "occ-count" or list(teacher.config.layers) != list(cfg.layers):
            raise ModelError(f"--teacher {path}: head {teacher.config.head}, layers {list(teacher.config.layers)}; "
                             f"the student has the occ-count head and layers {list(cfg.layers)}")
        out.append(occupancy_probability(teacher, tr, points))
    return np.mean(out, axis=0).astype(np.float32)


def occupancy_probability(model, split: dict, points=None) -> np.ndarray:
    """An occ-count model's occupancy probability per label cell [N, s, s] on every sample of ``split``
    (its own input layers; ``points`` where a layer needs the LiDAR points)."""
    return batched_outputs(model, split, list(model.config.layers), lambda o: torch.sigmoid(o[:, 0]).numpy(),
                           points=points)


def load_checkpoint(path: Path):
    if not Path(path).is_file():
        raise ModelError(f"{path}: no such checkpoint")
    ck = _read_checkpoint(path, "cpu")
    try:
        model = build(ck["config"])
        model.load_state_dict(ck["model"])
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:   # a torch file, not one of ours
        raise ModelError(f"{path}: not a ScaR checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") \
            from None
    model.eval()
    return model, ck


def _read_checkpoint(path, device) -> dict:
    """torch.load of a checkpoint, or ModelError naming the file (a truncated or foreign file raised pickle's
    own errors as a traceback: review, eighteenth session)."""
    try:
        ck = torch.load(path, map_location=device, weights_only=False)
    except Exception as exc:   # pickle, zip and torch raise several unrelated types on a file that is not one
        raise ModelError(f"{path}: cannot read the checkpoint ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
    if not isinstance(ck, dict):
        raise ModelError(f"{path}: not a ScaR checkpoint (a {type(ck).__name__})")
    return ck
