"""`somv2v train | evaluate | export` (torch is imported only by train and export)."""

from __future__ import annotations

import argparse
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


def cmd_train(args) -> int:
    _need_torch()
    from somv2v.scar.train import TrainConfig, train

    if args.epochs < 1 or args.batch < 1 or args.stride < 1:
        raise SomError("--epochs, --batch and --stride must be >= 1")
    ms = [int(m) for m in args.milestones.split(",")] if args.milestones else None
    cfg = TrainConfig(variant=args.variant, vtds=_vtds(args.vtd), epochs=args.epochs, batch=args.batch,
                      lr=args.lr, milestones=ms, stride=args.stride, seed=args.seed, device=args.device,
                      threads=args.threads, target=args.target, augment=args.augment)
    out = Path(args.out or f"runs/{args.variant}-{'+'.join(cfg.vtds)}")
    best = train(cfg, Path(args.data), out, resume=args.resume, progress=not args.quiet)
    print(f"train: best checkpoint {best}")
    if args.export:
        return _export(best, Path(args.export), Path(args.data), cfg.vtds[0])
    return 0


def _export(ckpt: Path, out: Path, data: Path | None, vtd: str) -> int:
    import numpy as np

    from somv2v.scar.export import export_onnx, parity
    from somv2v.scar.train import load_checkpoint

    model, ck = load_checkpoint(ckpt)
    tc = ck["train_config"]
    meta = {"config": ck["config"], "train_config": tc, "epochs_done": ck["epoch"],
            "best_val_loss": ck["best_val"], "samples": ck.get("samples", {}),
            "target": tc.get("target", "density")}
    export_onnx(model, out, meta)
    x = None
    if data is not None and (data / vtd / "manifest.json").exists():
        from somv2v.world.dataset import load_samples
        x = load_samples(data, vtd, "val")["features"][:64].astype(np.float32)
    if x is None:
        rng = np.random.default_rng(0)
        x = (rng.random((16, 3, 80, 80)) * np.array([50.0, 8.0, 100.0])[None, :, None, None]).astype(np.float32)
    rel = parity(model, out, x)
    size = out.stat().st_size
    print(f"export: wrote {out} ({size / 2**20:.2f} MiB); ONNX Runtime vs PyTorch max relative error {rel:.2e}")
    if rel > 1e-4:
        raise SomError(f"ONNX parity {rel:.2e} exceeds 1e-4")
    return 0


def cmd_export(args) -> int:
    _need_torch()
    return _export(Path(args.checkpoint), Path(args.out), Path(args.data) if args.data else None, args.vtd)


def cmd_evaluate(args) -> int:
    from somv2v.scar.evaluate import evaluate, format_table, write_json

    ex = {} if args.figures else None
    res = evaluate(args.model, Path(args.data), _vtds(args.vtd), args.split, threads=args.threads, examples=ex)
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
        p.add_argument("--variant", default="w8-d10", help="paper, w4, w8, w4-d10, w8-d10")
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
        p.add_argument("--out", default=None, help="run directory (default runs/VARIANT-VTDS)")
        p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
        p.add_argument("--export", default=None, help="export the best checkpoint to this ONNX file")
        p.add_argument("--quiet", action="store_true")
        p.set_defaults(func=cmd_train)
    elif name == "export":
        p = sub.add_parser("export", help="export a checkpoint to ONNX and check parity with PyTorch")
        p.add_argument("checkpoint")
        p.add_argument("--out", required=True)
        p.add_argument("--data", default="data", help="take parity inputs from this dataset's val split")
        p.add_argument("--vtd", default="high")
        p.set_defaults(func=cmd_export)
    elif name == "evaluate":
        p = sub.add_parser("evaluate", help="P_cla / P_reg per VTD on the test split, with baselines")
        p.add_argument("--model", default=None, help="ONNX model (default: the shipped one)")
        p.add_argument("--data", default="data")
        p.add_argument("--vtd", default="high,medium,low")
        p.add_argument("--split", default="test", choices=["train", "val", "test"])
        p.add_argument("--threads", type=int, default=None)
        p.add_argument("--json", default=None, help="also write the results here")
        p.add_argument("--figures", default=None, help="also write the breakdown (Fig. 10) and example PNGs here")
        p.set_defaults(func=cmd_evaluate)
    else:  # pragma: no cover - the dispatcher only passes the three names above
        raise SomError(f"unknown ScaR command {name}")
