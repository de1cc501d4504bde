"""`somv2v channel fit` and `somv2v channel validate`.

The dispatcher (runtime/cli.py) imports ``register`` lazily. Errors are SomError subclasses: the
dispatcher prints their message, no traceback.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .errors import ChannelDatasetError
from .params import PARAMS_PATH, VTDS, ChannelParams, save_params


def register(subparsers, name: str = "channel") -> None:
    p = subparsers.add_parser(name, help="fit / validate the channel model",
                              description="Fit the multi-modal channel model to the ray-traced dataset, "
                                          "and verify it against ray tracing and baselines (paper Sec. VI).")
    sub = p.add_subparsers(dest="channel_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])

    f = sub.add_parser("fit", help="fit chi, nu, sigma_rho, K, Theta, vartheta, virtual delay per VTD")
    f.add_argument("--data", default="data", help="dataset root holding <vtd>/manifest.json (default: data)")
    f.add_argument("--vtd", nargs="+", choices=VTDS, help="VTDs to fit (default: all present)")
    f.add_argument("--out", default=str(PARAMS_PATH), help=f"parameter JSON (default: {PARAMS_PATH})")
    f.add_argument("--max-snapshots", type=int, default=400, help="training snapshots used per VTD (evenly spaced)")
    f.add_argument("--no-figures", action="store_true", help="do not write the fit PNGs")
    f.add_argument("--vartheta-snapshots", type=int, default=8,
                   help="training snapshots re-solved with Sionna RT at 27/28/29 GHz to fit vartheta (0: skip)")
    f.set_defaults(func=cmd_fit)

    v = sub.add_parser("validate", help="Figs. 11-14 and the error table vs ray tracing")
    v.add_argument("--data", default="data", help="dataset root (default: data)")
    v.add_argument("--vtd", nargs="+", choices=VTDS, help="VTDs (default: all present)")
    v.add_argument("--params", default=None, help=f"parameter JSON (default: {PARAMS_PATH})")
    v.add_argument("--out", default="out/channel_validate", help="output folder for PNGs and tables (default: out/channel_validate)")
    v.add_argument("--split", default="test", choices=("test", "val"), help="held-out split (default: test)")
    v.add_argument("--windows", type=int, default=6, help="evaluation windows per VTD (x all links)")
    v.add_argument("--no-3gpp", action="store_true", help="skip the TR 38.901 / TR 37.885 baselines (need Sionna)")
    v.add_argument("--density", default="scar", metavar="scar|label|MODEL.onnx",
                   help="density maps fed to the models: ScaR predictions of the shipped model (scar, default), "
                        "of another ONNX model, or the ray-traced labels (label: an ORACLE mode, the maps come "
                        "from the very ray tracing the models are compared with; not a result of the system)")
    v.add_argument("--dt", type=float, default=None,
                   help="sampling step in s (default: chosen for the speed, Nyquist >= 1.25 x the largest Doppler)")
    v.add_argument("--no-fcf", action="store_true", help="skip Fig. 11 (FCF per band: 16 model seeds per link)")
    v.add_argument("--seed", type=int, default=0)
    v.set_defaults(func=cmd_validate)


def _vtds(root: Path, wanted):
    from somv2v.world.dataset import refuse_multi_scene

    from .rtdata import available_vtds
    refuse_multi_scene(root, "the channel tools (fit, validate)")
    have = available_vtds(root)
    if wanted:
        missing = [x for x in wanted if x not in have]
        if missing:
            raise ChannelDatasetError(f"{root}: no ray-traced data for VTD(s) {missing} (present: {have or 'none'})")
        return list(wanted)
    if not have:
        raise ChannelDatasetError(f"{root}: no ray-traced dataset (expected <vtd>/manifest.json and snap_*.npz; "
                                  "run `somv2v dataset build`)")
    return have


def cmd_fit(args) -> int:
    if args.max_snapshots < 1:   # 0 wrote the defaults marked fitted over the shipped file; < 0 a traceback
        from somv2v.errors import SomError
        raise SomError(f"--max-snapshots {args.max_snapshots}: must be >= 1")
    from somv2v.channel import map_kernels
    map_kernels.warm_up()   # compiled map tests (equal to numpy, faster); numpy without numba
    import numpy as np
    from .fit import fit_vtd, plot_fit
    from .rtdata import RTDataset
    root = Path(args.data)
    out = Path(args.out)
    from somv2v.outputs import refuse_input
    refuse_input(out, "--out", root)
    blocks = {}
    if out.exists():
        try:
            doc = json.loads(out.read_text())
            blocks = {k: ChannelParams.from_dict(b) for k, b in doc.get("vtd", {}).items()}
        except Exception:  # noqa: BLE001 - an unreadable old file is replaced
            blocks = {}
    for vtd in _vtds(root, args.vtd):
        t = time.time()
        ds = RTDataset(root, vtd)
        p, diag = fit_vtd(ds, max_snapshots=args.max_snapshots)
        blocks[vtd] = p
        info = diag["info"]
        print(f"[{vtd}] {info['snapshots_used']} train snapshots x {len(ds.links)} links ({time.time() - t:.1f} s)")
        print(f"  K = {p.k_factor_db:.2f} dB (std {info.get('k_factor_db_std', float('nan')):.2f}, LoS blocked in "
              f"{100 * info['los_blocked_fraction']:.1f} %)   Theta GR/s/d = {p.theta_gr:.3f}/{p.theta_s:.3f}/{p.theta_d:.3f}")
        print(f"  static:  chi = {p.chi_s:.4g} 1/s  nu = {p.nu_s:.3f}  sigma_rho = {p.sigma_rho_s_db:.2f} dB")
        print(f"  dynamic: chi = {p.chi_d:.4g} 1/s  nu = {p.nu_d:.3f}  sigma_rho = {p.sigma_rho_d_db:.2f} dB")
        print(f"  virtual-link delay mean = {p.tau_virtual_mean_s * 1e9:.2f} ns   path gain = {p.pl_intercept_db:.1f} dB"
              f" - 10*{p.pl_exponent:.2f}*log10(d)")
        if args.vartheta_snapshots > 0:
            from .fit_vartheta import fit_vartheta
            train = ds.snapshots_in("train")
            pick = [train[i] for i in np.linspace(0, len(train) - 1, min(args.vartheta_snapshots, len(train))).astype(int)]
            try:
                vt, vinfo = fit_vartheta(ds.manifest.get("scenario"), vtd, pick, log=print)
                p.vartheta = vt
                p.extra["vartheta_source"] = (f"Sionna RT at 27/28/29 GHz, {len(pick)} train snapshots, "
                                              f"SE {vinfo['vartheta_se']:.3f}")
                info.update(vinfo)
            except Exception as exc:  # noqa: BLE001 - no RT here: vartheta stays as it was, and we say so
                p.extra["vartheta_source"] = f"not fitted ({exc})"
            print(f"  vartheta = {p.vartheta:.4f} ({p.extra['vartheta_source']})")
        else:
            p.extra["vartheta_source"] = "not fitted (--vartheta-snapshots 0); single-frequency RT cannot identify it"
        p.extra["fit_info"] = info
        if not args.no_figures:
            png = out.with_name(f"{out.stem}_fit_{vtd}.png")
            plot_fit(p, diag, png, f"channel fit, {vtd} VTD ({info['snapshots_used']} train snapshots)")
            print(f"  figure: {png}")
    path = save_params(blocks, out, meta={"data": str(root), "fitted_at": time.strftime("%Y-%m-%d %H:%M:%S")})
    print(f"parameters: {path}")
    return 0


def cmd_validate(args) -> int:
    import math

    from somv2v.errors import SomError
    if args.windows < 1:
        raise SomError(f"--windows {args.windows}: should be >= 1")
    # a negative, huge or NaN step ended in a traceback deep in the statistics (a probe, twentieth session)
    if args.dt is not None and not (math.isfinite(args.dt) and 0 < args.dt <= 1.0):
        raise SomError(f"--dt {args.dt}: should be a sampling step in seconds, > 0 and at most 1")
    from somv2v.outputs import check_output_dir
    check_output_dir(args.out, "--out")   # before the validation, not after it
    from somv2v.channel import map_kernels
    map_kernels.warm_up()   # compiled map tests (equal to numpy, faster); numpy without numba
    import numpy as np
    from .rtdata import RTDataset
    from .validate import ValidateConfig, error_table, evaluate_vtd, make_figures, street_table, summarise
    root = Path(args.data)
    cfg = ValidateConfig(split=args.split, windows=args.windows, seed=args.seed, with_3gpp=not args.no_3gpp,
                         dt_s=args.dt)
    scar = None
    if args.density != "label":
        from somv2v.scar.infer import ScarModel
        scar = ScarModel.load(None if args.density == "scar" else args.density)
        print(f"density maps: ScaR predictions of {scar.path}")
    else:
        print("density maps: ray-traced labels (ORACLE mode: the maps come from the reference itself)")
    all_res, params = {}, {}
    for vtd in _vtds(root, args.vtd):
        t = time.time()
        p = ChannelParams.load(vtd, args.params)
        if not p.fitted:
            print(f"[{vtd}] warning: no fitted parameters (run `somv2v channel fit`); using defaults", file=sys.stderr)
        ds = RTDataset(root, vtd, scar=scar)
        all_res[vtd] = evaluate_vtd(ds, p, cfg, log=lambda m: print(f"[{vtd}] {m}", file=sys.stderr))
        params[vtd] = p
        print(f"[{vtd}] {all_res[vtd]['n_pairs']} window-links from {len(all_res[vtd]['windows'])} {cfg.split} windows "
              f"({time.time() - t:.1f} s)")
    out = Path(args.out)
    figs = make_figures(all_res, params, out, cfg, fcf=not args.no_fcf)
    summaries = {v: summarise(r, cfg.bootstrap) for v, r in all_res.items()}
    table = error_table(summaries, "sub")
    table1 = error_table(summaries, "one")
    streets = street_table(all_res)
    print()
    print(f"Error to ray tracing, {cfg.subband_hz / 1e6:.0f} MHz sub-band at fc (mean +- bootstrap SE by unordered link; d = paired difference to proposed, > 0 = worse):")
    print(table)
    print()
    print("Same at the single frequency fc:")
    print(table1)
    print()
    print("RMSE |TACF| 0-50 ms by street type (sub-band):")
    print(streets)
    (out / "error_table.txt").write_text(f"sub-band {cfg.subband_hz / 1e6:.0f} MHz at fc\n{table}\n\n"
                                         f"single frequency fc\n{table1}\n\n{streets}\n")
    doc = {"density": "label (oracle)" if args.density == "label" else str(getattr(scar, "path", args.density)),
           "split": cfg.split, "params": str(args.params or PARAMS_PATH), "data": str(root),
           "sets": summaries}
    # written last and atomically: scripts/channel_validation.sh takes a set whose error_table.json exists as done
    tmp = out / "error_table.json.tmp"
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(out / "error_table.json")
    print()
    for f in figs:
        print(f"figure: {f}")
    return 0
