"""Fitting the frequency-dependent factor (f/fc)^vartheta from Sionna RT solved at several frequencies.

The dataset is ray traced at fc only, where (f/fc)^vartheta = 1, so vartheta cannot come from it.
Here the same world (``somv2v.world``: the scenario file of the dataset's manifest, same VTD) is
solved again at a few frequencies across the band (default 27, 28, 29 GHz) for some training
snapshots. The model puts (f/fc)^vartheta on every non-LoS component and not on the LoS, so for
every link with a LoS path the ratio R(f) = P_nonLoS(f) / P_LoS(f) (free-space factor common to
both cancels) obeys ln R(f) - ln R(fc) = 2 vartheta ln(f/fc); vartheta is the least-squares slope
through the origin. Needs the `rt` extra (Sionna RT, libLLVM 19 on CPU).
"""
from __future__ import annotations

import numpy as np

from .errors import ChannelDatasetError


def fit_vartheta(scenario_path, vtd: str, snapshots, freqs_hz=(27e9, 28e9, 29e9), fc_hz: float = 28e9,
                 log=print) -> tuple[float, dict]:
    try:
        from somv2v.world.raytrace import RayTracer, RTConfig
        from somv2v.world.scenario import load_scenario
        from somv2v.world.scene import World
    except Exception as exc:  # noqa: BLE001
        raise ChannelDatasetError(f"vartheta fit needs the world package and Sionna RT: {exc}") from None
    sc = load_scenario(scenario_path)
    rt = RayTracer(World(sc, vtd), RTConfig(samples_per_src=50_000))
    ratios = {f: [] for f in freqs_hz}
    try:
        for s in snapshots:
            per_f = {}
            for f in freqs_hz:
                rt.scene.frequency = float(f)
                out = rt.solve(int(s))
                per_f[f] = out
            for name in per_f[freqs_hz[0]]:
                r = []
                for f in freqs_hz:
                    lp = per_f[f][name]
                    p = lp.power
                    los = (lp.kind > 0).sum(1) == 0
                    pl, pn = p[los].sum(), p[~los].sum()
                    r.append(np.log(pn / pl) if pl > 0 and pn > 0 else np.nan)
                for f, v in zip(freqs_hz, r):
                    ratios[f].append(v)
            log(f"  vartheta: snapshot {s} solved at {len(freqs_hz)} frequencies")
    finally:
        rt.scene.frequency = float(fc_hz)
        rt.close()
    R = np.array([ratios[f] for f in freqs_hz])           # [F, links]
    i0 = int(np.argmin([abs(f - fc_hz) for f in freqs_hz]))
    ok = np.all(np.isfinite(R), axis=0)
    if not np.any(ok):
        raise ChannelDatasetError("vartheta fit: no link with both LoS and non-LoS power")
    y = (R[:, ok] - R[i0, ok]).reshape(-1)
    x = np.repeat(2 * np.log(np.asarray(freqs_hz) / fc_hz), int(ok.sum()))
    vt = float(np.dot(x, y) / np.dot(x, x))
    resid = y - vt * x
    info = {"vartheta_links": int(ok.sum()), "vartheta_freqs_hz": list(map(float, freqs_hz)),
            "vartheta_snapshots": [int(s) for s in snapshots], "vartheta_resid_std": float(np.std(resid)),
            "vartheta_se": float(np.std(resid) / np.sqrt(max(np.dot(x, x), 1e-30)))}
    return vt, info
