"""`somv2v train | evaluate | export` (torch is imported only by train and export)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from somv2v.errors import SomError
from somv2v.help_format import DefaultsOnceFormatter


def _need_torch():
    try:
        import torch  # noqa: F401
    except ImportError:
        raise SomError("this command needs PyTorch: install the `train` extra (scripts/setup.sh all)") from None


def _vtds(text: str) -> list[str]:
    v = [x.strip() for x in text.split(",") if x.strip()]
    if not v:
        raise SomError("--vtd: give at least one traffic density")
    return v


def _layers(text: str | None) -> list[str]:
    from somv2v.scar.features import check_layers
    return list(check_layers([x.strip() for x in (text or "").split(",") if x.strip()]))


def _point_aug(text: str | None) -> dict:
    """--point-aug "yaw_deg=180,dropout=0.3,..." -> the PointAugment fields ("on": the defaults)."""
    if not text:
        return {}
    from dataclasses import fields

    from somv2v.scar.augment import PointAugment
    names = {f.name for f in fields(PointAugment)}
    out = {}
    for item in (x.strip() for x in text.split(",") if x.strip() and x.strip() != "on"):
        k, _, v = item.partition("=")
        if k not in names or not v:
            raise SomError(f"--point-aug {item!r}: give NAME=VALUE with NAME in {', '.join(sorted(names))}")
        try:
            out[k] = float(v)
        except ValueError:
            raise SomError(f"--point-aug {item!r}: {v!r} is not a number") from None
        share = k in ("prob", "dropout")
        if not math.isfinite(out[k]) or out[k] < 0 or (share and out[k] > 1):
            raise SomError(f"--point-aug {item!r}: should be finite and >= 0" + (", at most 1" if share else ""))
    return {**{f.name: f.default for f in fields(PointAugment)}, **out}


# the most CPU threads --threads takes, as the scar node bounds its infer_threads / feature_threads:
# `evaluate --threads 100000` hung starting ONNX Runtime's pool (a CLI probe, 23rd session)
MAX_THREADS = 256


def _check_threads(threads, default: str) -> None:
    if threads is not None and not 0 <= threads <= MAX_THREADS:   # -1 was taken as the default (a probe)
        raise SomError(f"--threads {threads}: should be in 0..{MAX_THREADS} (0: {default})")


def _check_train_numbers(args) -> None:
    """The numbers torch would refuse with a traceback, refused here in one line (a probe, twentieth session)."""
    import math
    if not (math.isfinite(args.lr) and args.lr > 0):
        raise SomError(f"--lr {args.lr}: should be a finite number > 0")
    if not (math.isfinite(args.weight_decay) and args.weight_decay >= 0):
        raise SomError(f"--weight-decay {args.weight_decay}: should be a finite number >= 0")
    _check_threads(args.threads, "torch's default")
    if args.seed < 0:   # numpy's default_rng refused it with a traceback, after the data had loaded (a review)
        raise SomError(f"--seed {args.seed}: should be an integer >= 0")
    if args.teacher and not (0 <= args.distill < 1):
        raise SomError(f"--distill {args.distill}: should be in [0, 1)")
    if args.device not in ("auto", "cpu", "cuda"):
        raise SomError(f"--device {args.device!r}: should be auto, cpu or cuda")
    if args.device == "cuda":
        import torch
        if not torch.cuda.is_available():
            raise SomError("--device cuda: this torch has no CUDA device (use auto or cpu)")


# what --occ-loss, --count-loss, --occ-threshold and --distill are when not given (None: not given)
OCC_DEFAULTS = {"occ_loss": "focal", "count_loss": "poisson", "occ_threshold": 0.5, "distill": 0.5}


def _refuse_ignored_options(args) -> None:
    """`--occ-threshold 0.3` or `--occ-loss bce` without `--head occ-count`, and `--distill 0.5` without
    `--teacher`, were taken and ignored (a CLI probe, 23rd session): refused by name; the defaults filled in."""
    given = [f"--{k.replace('_', '-')}" for k in ("occ_loss", "count_loss", "occ_threshold")
             if getattr(args, k) is not None]
    if given and args.head != "occ-count":
        raise SomError(f"{' / '.join(given)}: only the occ-count head has them (--head occ-count --target count); "
                       f"this run has the {args.head} head")
    if args.distill is not None and not args.teacher:
        raise SomError(f"--distill {args.distill}: the weight of the teachers' soft target; give --teacher CKPT")
    for k, v in OCC_DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v)


def _milestones(text: str | None, epochs: int) -> list | None:
    if not text:
        return None
    try:
        ms = [int(m) for m in text.split(",")]
    except ValueError:
        raise SomError(f"--milestones {text!r}: give epochs as integers, e.g. 8,12") from None
    if any(m < 1 for m in ms):
        raise SomError(f"--milestones {text!r}: epochs are >= 1")
    late = [m for m in ms if m >= epochs]   # `--epochs 2 --milestones 10`: no lr change at all (a CLI probe,
    if late:                                # 23rd session); the lr halves after epoch M, for epoch M + 1 on
        raise SomError(f"--milestones {text!r}: the lr halves after epoch {late[0]}, and the last epoch is "
                       f"{epochs} (--epochs): give milestones below {epochs}")
    return ms


def cmd_train(args) -> int:
    _need_torch()
    from somv2v.scar.train import TrainConfig, train

    if args.epochs < 1 or args.batch < 1 or args.stride < 1 or args.frozen_stride < 1:
        raise SomError("--epochs, --batch, --stride and --frozen-stride must be >= 1")
    _refuse_ignored_options(args)
    _check_train_numbers(args)
    if args.export:   # before the training, not after it (a probe, twentieth session)
        from somv2v.outputs import check_output_file
        check_output_file(args.export, "--export")
    ms = _milestones(args.milestones, args.epochs)
    cfg = TrainConfig(variant=args.variant, vtds=_vtds(args.vtd), epochs=args.epochs, batch=args.batch,
                      lr=args.lr, milestones=ms, stride=args.stride, seed=args.seed, device=args.device,
                      threads=args.threads, target=args.target, augment=args.augment,
                      layers=_layers(args.layers), head=args.head, loss=args.loss, occ_loss=args.occ_loss,
                      count_loss=args.count_loss, count_weight=args.count_weight, occ_weight=args.occ_weight,
                      occ_threshold=args.occ_threshold, select=args.select,
                      reverse=args.reverse, frozen_stride=args.frozen_stride, weight_decay=args.weight_decay,
                      point_aug=_point_aug(args.point_aug), teachers=list(args.teacher),
                      distill=args.distill if args.teacher else 0.0, ema=args.ema)
    out = Path(args.out or f"runs/{args.variant}-{'+'.join(cfg.vtds)}")
    best = train(cfg, Path(args.data), out, resume=args.resume, progress=not args.quiet)
    print(f"train: best checkpoint {best}")
    if args.export:
        return _export(best, Path(args.export), Path(args.data), cfg.vtds[0])
    return 0


def _export(ckpt: Path, out: Path, data: Path | None, vtd: str, occ_threshold: float | None = None) -> int:
    import dataclasses

    from somv2v.scar.train import load_checkpoint

    from somv2v.world.dataset import read_manifest
    if data is not None and (vtd is not None or not Path(data).is_dir()):
        read_manifest(data, vtd or "high")   # a dataset that is not there stops the export before anything else
    model, ck = load_checkpoint(ckpt)
    tc = ck["train_config"]
    if vtd is None:   # "high" was the default: a model trained on low VTD only failed with --data (a review)
        vtd = (tc.get("vtds") or ["high"])[0]
        if data is not None:
            read_manifest(data, vtd)
    if occ_threshold is not None:  # the occ-count head's cut is not learnt: it may be set on validation data
        if model.config.head != "occ-count":
            raise SomError(f"--occ-threshold: {ckpt} has the {model.config.head} head, not occ-count")
        from somv2v.scar.recut import check_cut
        check_cut(occ_threshold)
        model.config = dataclasses.replace(model.config, occ_threshold=occ_threshold)
    meta = {"config": model.config.to_dict(), "train_config": tc, "epochs_done": ck["epoch"],
            "best_val_loss": ck["best_val"], "samples": ck.get("samples", {}),
            "target": tc.get("target", "density"), "select": ck.get("select", "loss"),
            "best_criterion": ck.get("best_criterion", -ck["best_val"]), "data": ck.get("data", {})}
    if "occupancy_baseline_density" in ck:  # lets `evaluate` run on a dataset without a train split
        meta["occupancy_baseline_density"] = ck["occupancy_baseline_density"]
    # written beside --out and moved there only once its parity holds: a model that failed the check had already
    # replaced the one at --out (README's recipe exports over somv2v/data/scar_default.onnx; a review)
    import os
    import tempfile
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".partial.onnx", dir=out.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        rel, on = _export_checked(model, tmp, meta, data, vtd)
        if rel > 1e-4:
            raise SomError(f"ONNX parity {rel:.2e} exceeds 1e-4 (on {on}); {out} left as it was")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    print(f"export: wrote {out} ({out.stat().st_size / 2**20:.2f} MiB); ONNX Runtime vs PyTorch max relative error "
          f"{rel:.2e} on {on}")
    return 0


def _export_checked(model, out: Path, meta: dict, data, vtd: str) -> tuple[float, str]:
    """Export to `out` and measure its parity with PyTorch: (max relative error, on what inputs)."""
    import numpy as np

    from somv2v.scar.export import export_onnx, parity
    from somv2v.scar.features import POINT_LAYERS
    export_onnx(model, out, meta)
    x = None
    layers = tuple(model.config.layers)
    if data is not None and not any(x in POINT_LAYERS for x in layers):
        from somv2v.scar.features import stack_layers
        v = _parity_samples(data, vtd)
        if v is None:
            print(f"export: {data} has no {vtd} val samples; checking parity on random inputs")
        else:
            k = slice(0, 64)
            x = stack_layers(v["features"][k], v["boxes"][k], v["tx_pos"][k], v["rx_pos"][k], layers)
    on = f"{len(x)} val samples of {data}" if x is not None else "random inputs"
    if x is None:
        rng = np.random.default_rng(0)
        c = model.config.in_channels
        x = (rng.random((16, c, 80, 80)) * np.array([50.0, 8.0, 100.0] + [1.0] * (c - 3))[None, :, None, None]
             ).astype(np.float32)
    return parity(model, out, x), on


def _parity_samples(data: Path, vtd: str) -> dict | None:
    """Some val samples of ``data`` for the export's parity check (None: it has no val split). A dataset that is
    not there is one line: it fell back to random inputs without a word (a probe, twentieth session), and a
    multi-scene dataset (no DATA/VTD/manifest.json) always took that path. Of a multi-scene dataset, the first
    scene with val samples; of a scene, about 40 of its snapshots (not the whole split)."""
    from somv2v.errors import EmptySplitError
    from somv2v.scar.data import load_split
    from somv2v.world.dataset import is_multiscene, read_manifest, read_scenes, shard_paths
    read_manifest(data, vtd)
    roots = [Path(sc["root"]) for sc in read_scenes(data)] if is_multiscene(data) else [data]
    for root in roots:
        if not (root / vtd / "manifest.json").exists():
            continue
        for stride in (max(1, len(shard_paths(root, vtd)) // 40), 1):
            try:
                return load_split(root, [vtd], "val", stride=stride)
            except EmptySplitError:
                continue
    return None


def cmd_export(args) -> int:
    from somv2v.outputs import check_output_file
    if str(args.checkpoint).endswith(".onnx"):  # an exported model: only its cut and its rounding can change
        import os
        import tempfile

        from somv2v.scar.recut import set_occ_threshold
        from somv2v.scar.round_counts import check_roundable, set_round_counts
        if args.occ_threshold is None and not args.round_counts:
            raise SomError(f"{args.checkpoint}: an ONNX model can only be re-exported with --occ-threshold "
                           f"or --round-counts")
        src, out = Path(args.checkpoint), Path(args.out)
        if args.round_counts:
            check_roundable(src)   # before anything is written (--out may be the input)
        with tempfile.TemporaryDirectory(dir=out.parent if out.parent.is_dir() else None) as tmp:
            cur = src
            if args.occ_threshold is not None:
                cur = set_occ_threshold(cur, Path(tmp) / "cut.onnx", args.occ_threshold, args.why or "")
            if args.round_counts:
                cur = set_round_counts(cur, Path(tmp) / "rounded.onnx", args.why or "")
            out.parent.mkdir(parents=True, exist_ok=True)
            os.replace(cur, out)   # only a complete model replaces --out
        if args.occ_threshold is not None:
            print(f"export: wrote {out} with occupancy cut {args.occ_threshold:g}")
        if args.round_counts:
            print(f"export: wrote {out} with its counts rounded to whole scatterers")
        return 0
    if args.round_counts:
        raise SomError("--round-counts: export the checkpoint first, then round the exported .onnx")
    _need_torch()
    check_output_file(args.out, "--out")
    from somv2v.outputs import refuse_input
    refuse_input(args.out, "--out", args.checkpoint, args.data)   # (an .onnx may be re-cut in place, above)
    return _export(Path(args.checkpoint), Path(args.out), Path(args.data) if args.data else None, args.vtd,
                   args.occ_threshold)


def cmd_evaluate(args) -> int:
    from somv2v.scar.evaluate import evaluate, format_table, write_json

    from somv2v.outputs import check_output_file
    _check_threads(args.threads, "ONNX Runtime's default")
    if args.json:   # before the evaluation, not after it
        check_output_file(args.json, "--json")
        from somv2v.outputs import refuse_input
        refuse_input(args.json, "--json", args.data, getattr(args, "model", None))
    if args.figures:
        from somv2v.outputs import check_output_dir
        check_output_dir(args.figures, "--figures")
    ex = {} if args.figures else None
    res = evaluate(args.model, Path(args.data), _vtds(args.vtd), args.split, threads=args.threads, examples=ex,
                   reverse=args.reverse)
    print(format_table(res))
    if args.json:
        write_json(res, Path(args.json))
        print(f"evaluate: wrote {args.json}")
    if args.figures:
        from somv2v.scar.figures import breakdown_figure, example_figure

        d = Path(args.figures)
        print(f"evaluate: wrote {breakdown_figure(res, d / 'scar_breakdown.png')}")
        for vtd, e in ex.items():
            p = example_figure(e, d / f"scar_example_{vtd}.png",
                               f"{vtd} VTD, {args.split} snapshot {e['snapshot']}, link {e['link']}")
            print(f"evaluate: wrote {p}")
    return 0


def register(sub, name):
    if name == "train":
        p = sub.add_parser("train", help="train the ScaR SegNet (Table III schedule)",
                           formatter_class=DefaultsOnceFormatter)
        p.add_argument("--data", default="data", help="dataset directory")
        p.add_argument("--variant", default="w8-d10", help="paper, w4, w8, w4-d10, w8-d10, w4-d10-skip, w8-d10-skip "
                       "(the shipped default's), w8-d10-skip-in (somv2v/scar/segnet.py VARIANTS)")
        p.add_argument("--vtd", default="high,medium,low", help="train on these VTDs together")
        p.add_argument("--epochs", type=int, default=100)
        p.add_argument("--batch", type=int, default=32)
        p.add_argument("--lr", type=float, default=1e-3)
        p.add_argument("--milestones", default=None, help="epochs where lr halves (default 40%%,80%% of epochs)")
        p.add_argument("--stride", type=int, default=1, help="use every N-th training snapshot")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
        p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
        p.add_argument("--target", default="density", choices=["density", "count"],
                       help="regress the density (paper) or the scatterers per label cell")
        p.add_argument("--augment", action="store_true",
                       help="random flips/transposes of maps and labels (the problem's symmetries)")
        from somv2v.scar.features import FEATURE_LAYERS
        p.add_argument("--layers", default="", help="extra input layers, comma-separated: "
                       + ", ".join(FEATURE_LAYERS) + " (docs/scar/README.md)")
        p.add_argument("--head", default="relu", choices=["relu", "softplus", "linear", "occ-count"])
        p.add_argument("--loss", default="mse", choices=["mse", "l1", "poisson"], help="for single-map heads")
        p.add_argument("--occ-loss", default=None, choices=["focal", "bce"], help="occ-count head (default focal)")
        p.add_argument("--count-loss", default=None, choices=["poisson", "l1"],
                       help="occ-count head, on label-positive cells (default poisson)")
        p.add_argument("--count-weight", default="cells", choices=["cells", "density"],
                       help="occ-count head: weigh each positive cell's count error alike (cells) or by 1 / its "
                       "cell area (density: P_reg's own weighting)")
        p.add_argument("--occ-weight", default="cells", choices=["cells", "density"],
                       help="occ-count head: the same for the positive cells in the occupancy loss")
        p.add_argument("--occ-threshold", type=float, default=None, help="occ-count head: occupancy from which "
                       "a cell is non-zero at inference (default 0.5)")
        p.add_argument("--select", default="loss", choices=["loss", "p_reg", "p_cla", "p_reg_all", "p_reg_count",
                                                            "heldout_p_reg", "heldout_p_cla"],
                       help="validation figure that picks best.pt (never the test split); heldout_*: on the "
                       "held-out validation scenes alone. OUT/best_by/ keeps the best under every criterion")
        p.add_argument("--reverse", default="keep", choices=["keep", "drop", "max", "mean"],
                       help="reverse-link twins (same features): keep, drop B->A, or merge labels (max/mean)")
        p.add_argument("--frozen-stride", type=int, default=1,
                       help="keep every N-th snapshot of a stretch where all vehicles stand")
        p.add_argument("--weight-decay", type=float, default=0.0)
        p.add_argument("--ema", type=float, default=0.0, help="decay per step of an exponential moving average of "
                       "the weights, which validation, best.pt and the export hold (0: off; e.g. 0.999); "
                       "OUT/raw_best.pt keeps the trained weights' own best")
        p.add_argument("--teacher", action="append", default=[], help="occ-count head: a trained checkpoint with the "
                       "same layers whose occupancy probability on the training samples is a soft target (repeat: "
                       "their mean, an ensemble distilled into one model)")
        p.add_argument("--distill", type=float, default=None, help="with --teacher: the soft target's weight in "
                       "the occupancy BCE, in [0, 1) (default 0.5: half the label's, half the teachers')")
        p.add_argument("--point-aug", default=None, help="point-level augmentation on regenerated LiDAR, e.g. "
                       "'prob=0.5,yaw_deg=180,translate_m=20,box_jitter=0.1,dropout=0.3,noise_m=0.02' or 'on'")
        p.add_argument("--out", default=None, help="run directory (default runs/VARIANT-VTDS)")
        p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
        p.add_argument("--export", default=None, help="export the best checkpoint to this ONNX file")
        p.add_argument("--quiet", action="store_true")
        p.set_defaults(func=cmd_train)
    elif name == "export":
        p = sub.add_parser("export", help="export a checkpoint to ONNX and check parity with PyTorch")
        p.add_argument("checkpoint", help="a training checkpoint (.pt), or an exported model (.onnx) whose "
                       "occupancy cut --occ-threshold sets or whose counts --round-counts rounds")
        p.add_argument("--out", required=True)
        p.add_argument("--data", default=None, help="take parity inputs from this dataset's val split (default: "
                                                    "random inputs)")
        p.add_argument("--vtd", default=None, help="with --data: the VTD of the parity inputs (default: the "
                       "first the checkpoint was trained on)")
        p.add_argument("--occ-threshold", type=float, default=None,
                       help="occ-count head: export with this occupancy cut instead of the trained one")
        p.add_argument("--round-counts", action="store_true",
                       help="with an .onnx count model: round its output to whole scatterers per cell "
                       "(somv2v/scar/round_counts.py)")
        p.add_argument("--why", default=None, help="with an .onnx input: where the cut or the rounding comes from "
                       "(kept in the metadata)")
        p.set_defaults(func=cmd_export)
    elif name == "evaluate":
        p = sub.add_parser("evaluate", help="P_cla / P_reg per VTD on the test split, with baselines")
        p.add_argument("--model", default=None, help="ONNX model (default: the shipped one)")
        p.add_argument("--data", default="data")
        p.add_argument("--vtd", default="high,medium,low")
        p.add_argument("--split", default="test", choices=["train", "val", "test"])
        p.add_argument("--threads", type=int, default=None, help=f"ONNX Runtime CPU threads, 0..{MAX_THREADS} "
                       "(0 or none: its default)")
        p.add_argument("--reverse", default="keep", choices=["keep", "drop", "max", "mean"],
                       help="reverse-link twins: keep both, drop B->A, or merge their labels")
        p.add_argument("--json", default=None, help="also write the results here")
        p.add_argument("--figures", default=None, help="also write the breakdown (Fig. 10) and example PNGs here")
        p.set_defaults(func=cmd_evaluate)
    else:  # pragma: no cover - the dispatcher only passes the three names above
        raise SomError(f"unknown ScaR command {name}")
