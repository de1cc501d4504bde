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
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from somv2v.errors import ModelError
from somv2v.scar.features import label_cell_area
from somv2v.scar.infer import TARGETS
from somv2v.scar.segnet import VARIANTS, build
from somv2v.world.dataset import load_samples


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

    def resolved_milestones(self) -> list[int]:
        if self.milestones:
            return list(self.milestones)
        return [max(1, round(0.4 * self.epochs)), max(1, round(0.8 * self.epochs))]


def load_split(root: Path, vtds: list[str], split: str, stride: int = 1) -> dict:
    parts = [load_samples(root, v, split) for v in vtds]
    out = {}
    for k in ("features", "labels", "boxes", "snapshot", "link"):
        out[k] = np.concatenate([p[k] for p in parts])
    out["vtd"] = np.concatenate([np.full(len(p["labels"]), i) for i, p in enumerate(parts)])
    if stride > 1:
        keep = out["snapshot"] % stride == 0
        out = {k: v[keep] for k, v in out.items()}
    return out


def target_counts(split: dict) -> np.ndarray:
    """Scatterers per label cell (density x cell area), float32 [N, s, s]."""
    area = label_cell_area(split["boxes"], split["labels"].shape[-1])
    return (split["labels"] * area[:, None, None]).astype(np.float32)


def dihedral_augment(x, y, rng: np.random.Generator):
    """Per sample, a random element of the square's symmetry group on maps [B,3,g,g] and label [B,s,s].

    Valid because every feature is a per-cell function of the geometry in the box frame: mirroring
    the world along x or y, or swapping the axes, mirrors or transposes the maps and the label in
    the same way (the cell area, and with it every density, is unchanged).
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
        x[m] = x[m].transpose(-2, -1)
        y[m] = y[m].transpose(-2, -1)
    return x, y


def _save_atomic(obj, path: Path):
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def evaluate_loss(model, x, y, device, loss_scale, batch=256) -> float:
    model.eval()
    tot, n = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(x), batch):
            xb = torch.from_numpy(x[i:i + batch].astype(np.float32)).to(device)
            yb = torch.from_numpy(y[i:i + batch]).to(device)
            tot += float(((model(xb) - yb) ** 2).sum()) * loss_scale
            n += yb.numel()
    return tot / max(n, 1)


def train(cfg: TrainConfig, data_root: Path, out_dir: Path, resume: bool = False, progress: bool = True) -> Path:
    from tqdm import tqdm

    if cfg.target not in TARGETS:
        raise ModelError(f"unknown target {cfg.target!r} (have {', '.join(TARGETS)})")
    if cfg.variant not in VARIANTS:
        raise ModelError(f"unknown configuration {cfg.variant!r} (have {', '.join(VARIANTS)})")
    out_dir.mkdir(parents=True, exist_ok=True)
    device = torch.device("cuda" if cfg.device == "auto" and torch.cuda.is_available() else
                          ("cpu" if cfg.device == "auto" else cfg.device))
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    tr = load_split(data_root, cfg.vtds, "train", cfg.stride)
    va = load_split(data_root, cfg.vtds, "val", cfg.stride)
    scale = cfg.loss_scale
    if cfg.target == "count":
        tr["labels"], va["labels"] = target_counts(tr), target_counts(va)
        scale = 1.0
    model = build(cfg.variant).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=cfg.resolved_milestones(), gamma=cfg.gamma)
    rng = np.random.default_rng(cfg.seed)
    start, history, best = 0, [], float("inf")
    last, best_path = out_dir / "last.pt", out_dir / "best.pt"
    if resume and last.exists():
        ck = torch.load(last, map_location=device, weights_only=False)
        if ck["train_config"] != asdict(cfg):
            raise ModelError(f"{last}: was trained with other settings; use another --out or drop --resume")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        sched.load_state_dict(ck["sched"])
        start, history, best = ck["epoch"], ck["history"], ck["best_val"]
        rng.bit_generator.state = ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
    loss_fn = nn.MSELoss()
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
            xb = torch.from_numpy(tr["features"][idx].astype(np.float32)).to(device)
            yb = torch.from_numpy(tr["labels"][idx]).to(device)
            if cfg.augment:
                xb, yb = dihedral_augment(xb, yb, rng)
            loss = loss_fn(model(xb), yb) * scale
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            lv = loss.item()
            run = 0.98 * run + 0.02 * lv if k else lv
            if k % 20 == 0:
                bar.set_postfix(loss=f"{run:.4f}", lr=f"{sched.get_last_lr()[0]:.1e}")
        sched.step()
        val = evaluate_loss(model, va["features"], va["labels"], device, scale)
        row = {"epoch": epoch + 1, "train_loss": run, "val_loss": val, "lr": sched.get_last_lr()[0],
               "seconds": time.perf_counter() - t0}
        history.append(row)
        if progress:
            print(f"epoch {epoch + 1}/{cfg.epochs}: train {run:.5f}  val {val:.5f}  "
                  f"({row['seconds']:.0f} s)", flush=True)
        ck = {"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
              "epoch": epoch + 1, "config": model.config.to_dict(), "train_config": asdict(cfg),
              "history": history, "best_val": min(best, val), "rng": rng.bit_generator.state,
              "torch_rng": torch.get_rng_state(), "samples": {"train": n, "val": len(va["labels"])}}
        if val < best:
            best = val
            _save_atomic(ck, best_path)
        _save_atomic(ck, last)
        (out_dir / "history.json").write_text(json.dumps(history, indent=1))
    return best_path


def load_checkpoint(path: Path):
    if not Path(path).is_file():
        raise ModelError(f"{path}: no such checkpoint")
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = build(ck["config"])
    model.load_state_dict(ck["model"])
    model.eval()
    return model, ck
