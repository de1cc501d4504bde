"""3GPP stochastic baselines on the same footing as ray tracing and the proposed model (issue 11).

Two cluster models, both from Sionna's TR 38.901 machinery (large-scale parameters, cluster
delays, powers and ray angles: ``sionna.phy.channel.tr38901``), both turned here into *path sets*
per frame (delay, baseband gain, Doppler) that go through the same ``tvtf_series`` and statistics
as ray tracing and the proposed model, on the same time grid:

* ``umi`` -- TR 38.901 UMi street canyon (Sionna's tables, spec 19.2), with the Tx vehicle in the
  BS role.
* ``v2v`` -- TR 37.885 V2V urban: the same procedure with the V2V large-scale and cluster
  parameters of TR 37.885 Table 6.2.3-1 (urban LoS/NLoS; ``V2V_URBAN_LOS`` / ``V2V_URBAN_NLOS``
  below, in the keys of Sionna's JSON tables, mu = a*log10(b + f_GHz) + c), and ZSD = ZSA with no
  ZOD offset (both ends are vehicles). The document itself was not at hand. The values are checked
  against two open implementations of the table (``tests/test_channel_tr37885.py`` pins them):
  ns-3 ``src/spectrum/model/three-gpp-channel-model.cc``, scenario "V2V-Urban" (nsnam/ns-3-dev-git
  0243367d), and QuaDRiGa ``quadriga_src/config/3GPP_37.885_Urban_{LOS,NLOS}.conf``
  (fraunhoferhhi/QuaDRiGa 03ce921e; cites TR 37.885 V15.1.0 Table 6.2.3-1, refitted from
  log10(1+fc) to log10(fc)). Where both agree the values follow them; the earlier transcription had
  the NLoS ASD, the NLoS cluster ASD, the per-cluster shadowing and the ZSD wrong (it kept UMi's).
  The one entry where they disagree is the NLoS delay spread: QuaDRiGa gives UMi NLoS's
  (-0.24 log10(1+fc) - 6.83, sigma 0.16 log10(1+fc) + 0.28, kept here), ns-3 gives
  -0.3 log10(1+fc) - 7.0, sigma 0.28. The NLOSv state (LoS blocked by a vehicle) is not modelled:
  every blocked link takes the NLoS tables.

Both use dual-mobility Doppler (TR 37.885 Sec. 6.2.3, replacing TR 38.901 eq. 7.5-25):
``f_D = (r_rx . v_R + r_tx . v_T) / lambda`` per ray, r the unit vectors of arrival at the Rx and
departure at the Tx. (The previous baseline gave the UT the relative velocity v_R - v_T: right for
the LoS ray, wrong for scattered rays: cars moving the same way got ~0 Hz scattered Doppler.)
LoS: a ray along the geometry with power K/(K+1) (K from the drop's LSP); NLoS rays P_n/M each,
scaled by 1/(K+1). One drop per evaluation window (no spatial-consistency procedure); inside the
window each ray's phase and delay evolve with its own Doppler (phase 2 pi f_D t, delay
-f_D t / f_c), as ``tvtf`` does inside a frame. A drop is shared by both directions of a link
(departure and arrival swap), so A->B and B->A are the same channel.

Needs the ``baselines`` extra (Sionna 2.x, which brings torch); imported only by validation.
"""
from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from somv2v import C, FC

V2V_URBAN_LOS = {
    "muDSa": -0.2, "muDSb": 1.0, "muDSc": -7.5, "sigmaDSa": 0.0, "sigmaDSb": 0.0, "sigmaDSc": 0.1,
    "muASDa": -0.1, "muASDb": 1.0, "muASDc": 1.6, "sigmaASDa": 0.0, "sigmaASDb": 0.0, "sigmaASDc": 0.1,
    "muASAa": -0.1, "muASAb": 1.0, "muASAc": 1.6, "sigmaASAa": 0.0, "sigmaASAb": 0.0, "sigmaASAc": 0.1,
    "muZSAa": -0.1, "muZSAb": 1.0, "muZSAc": 0.73, "sigmaZSAa": -0.04, "sigmaZSAb": 1.0, "sigmaZSAc": 0.34,
    "muK": 3.48, "sigmaK": 2.0, "numClusters": 12, "rTau": 3.0,
    "cDSa": 5.0, "cDSb": 0.0, "cDSc": 0.0, "cASD": 17.0, "cASA": 17.0, "cZSA": 7.0,
    "zeta": 4.0,        # per-cluster shadowing std (dB); UMi's is 3
}
V2V_URBAN_NLOS = {
    "muDSa": -0.24, "muDSb": 1.0, "muDSc": -6.83, "sigmaDSa": 0.16, "sigmaDSb": 1.0, "sigmaDSc": 0.28,
    "muASDa": -0.08, "muASDb": 1.0, "muASDc": 1.81, "sigmaASDa": 0.05, "sigmaASDb": 1.0, "sigmaASDc": 0.3,   # = ASA
    "muASAa": -0.08, "muASAb": 1.0, "muASAc": 1.81, "sigmaASAa": 0.05, "sigmaASAb": 1.0, "sigmaASAc": 0.3,
    "muZSAa": -0.04, "muZSAb": 1.0, "muZSAc": 0.92, "sigmaZSAa": -0.07, "sigmaZSAb": 1.0, "sigmaZSAc": 0.41,
    "numClusters": 19, "rTau": 2.1, "cASD": 22.0, "cASA": 22.0, "cZSA": 7.0, "zeta": 4.0,
}
MODELS = ("umi", "v2v")


@dataclass
class PathFrame:
    """A path set for ``tvtf`` (as ``ChannelResult`` / ``RTFrame``)."""
    t_s: float
    delay_s: np.ndarray
    gain: np.ndarray
    doppler_hz: np.ndarray
    kind: np.ndarray
    fc_hz: float = FC
    vartheta: float = 0.0


class Drop:
    """One 3GPP drop of one link: LoS ray + NLoS rays with fixed angles, evolving in time.

    ``frame(t, tx, rx, vt, vr)`` gives the path set of the frame starting at t (call in time order)."""

    def __init__(self, los: bool, k_lin: float, tau_c: np.ndarray, p_ray: np.ndarray, phi0: np.ndarray,
                 r_tx: np.ndarray, r_rx: np.ndarray, fc: float = FC, swapped: bool = False):
        self._args = (los, k_lin, tau_c, p_ray, phi0, r_tx, r_rx, fc)
        self.los, self.k = bool(los), float(k_lin) if los else 0.0
        self.tau_c, self.p, self.phi0 = tau_c, p_ray, phi0
        # a drop drawn for A->B serves B->A with departure and arrival swapped
        self.r_tx, self.r_rx = (r_rx, r_tx) if swapped else (r_tx, r_rx)
        self.fc, self.lam = fc, C / fc
        self._t = None

    def fresh(self, swapped: bool = False) -> "Drop":
        """The same drop, state reset; ``swapped``: for the reverse direction of the link."""
        return Drop(*self._args, swapped=swapped)

    def frame(self, t, tx, rx, vt, vr) -> PathFrame:
        tx, rx, vt, vr = (np.asarray(x, np.float64) for x in (tx, rx, vt, vr))
        d = rx - tx
        dist = float(np.linalg.norm(d))
        u = d / max(dist, 1e-9)
        fd_n = (self.r_rx @ vr + self.r_tx @ vt) / self.lam          # dual mobility, per ray
        if self._t is None:
            self.tau = dist / C + self.tau_c
            self.phase = self.phi0 - 2 * np.pi * np.mod(self.fc * self.tau, 1.0)
        else:   # each ray's phase and delay evolve with its Doppler since the last frame
            dt = t - self._t
            self.phase = self.phase + 2 * np.pi * self._fd * dt
            self.tau = self.tau - self._fd * dt / self.fc
        self._t, self._fd = t, fd_n
        w_n = 1.0 / (self.k + 1.0)
        g_n = np.sqrt(self.p * w_n) * np.exp(1j * self.phase)
        parts = [(self.tau, g_n, fd_n, np.full(self.tau.size, 2, np.uint8))]
        if self.los:
            f_l = float(u @ (vt - vr)) / self.lam
            g_l = np.sqrt(self.k / (self.k + 1.0)) * np.exp(-2j * np.pi * np.mod(self.fc * dist / C, 1.0))
            parts.insert(0, (np.array([dist / C]), np.array([g_l]), np.array([f_l]), np.zeros(1, np.uint8)))
        tau, g, fd, kind = (np.concatenate(x) for x in zip(*parts))
        return PathFrame(t_s=float(t), delay_s=tau, gain=g.astype(np.complex64), doppler_hz=fd, kind=kind, fc_hz=self.fc)


_PARAM_DIR = None


def _v2v_param_dir() -> Path:
    """Sionna-format JSON tables for TR 37.885 V2V urban: UMi's, with the V2V overrides."""
    global _PARAM_DIR
    if _PARAM_DIR is None:
        from sionna.phy.channel.tr38901 import models
        d = Path(tempfile.mkdtemp(prefix="somv2v-tr37885-"))
        for name, over in (("UMi_LoS.json", V2V_URBAN_LOS), ("UMi_NLoS.json", V2V_URBAN_NLOS),
                           ("UMi_O2I.json", {})):
            base = models.load_json(models.parameter_file(name, "19.2"))
            base.update(over)
            (d / name).write_text(json.dumps(base))
        _PARAM_DIR = d
    return _PARAM_DIR


def use_v2v_tables(scenario) -> None:
    """Turn a Sionna UMi scenario into TR 37.885 V2V urban: the V2V tables, and ZSD drawn like ZSA
    with no ZOD offset (TR 37.885 gives the same zenith spread at both ends of a V2V link; UMi's
    ZSD depends on the BS height and, in NLoS, tilts departures by an offset)."""
    pdir = _v2v_param_dir()
    scenario._parameter_file = lambda name: pdir / name     # V2V tables, same procedure
    scenario._load_params()
    base = scenario._compute_lsp_log_mean_std

    def zsd_as_zsa():
        base()
        mean, std = scenario._lsp_log_mean.clone(), scenario._lsp_log_std.clone()
        mean[..., 6] = scenario.get_param("muZSA")       # LSP order: DS, ASD, ASA, SF, K, ZSA, ZSD
        std[..., 6] = scenario.get_param("sigmaZSA")
        scenario._update_attr("_lsp_log_mean", mean)
        scenario._update_attr("_lsp_log_std", std)
        scenario._update_attr("_zod_offset", scenario._zod_offset * 0.0)

    scenario._compute_lsp_log_mean_std = zsd_as_zsa


def draw_drops(geoms: list[dict], model: str = "umi", seed: int = 0, fc: float = FC) -> list[Drop]:
    """One drop per geometry dict(tx_pos, rx_pos, los, swapped[, seed]) at the window start."""
    if model not in MODELS:
        raise ValueError(f"3GPP model {model!r}: expected one of {MODELS}")
    try:
        import torch
        import sionna.phy
        from sionna.phy.channel.tr38901 import PanelArray, UMi
    except Exception as exc:  # noqa: BLE001 - any import problem means the baseline is unavailable
        raise ImportError(f"3GPP baselines need Sionna 2.x (pip install 'somv2v[baselines]'): {exc}") from None
    sionna.phy.config.seed = int(seed)
    torch.manual_seed(int(seed))
    rng = np.random.default_rng([int(seed), MODELS.index(model)])

    def arr():
        return PanelArray(num_rows_per_panel=1, num_cols_per_panel=1, polarization="single",
                          polarization_type="V", antenna_pattern="omni", carrier_frequency=fc)

    B = len(geoms)
    if B == 0:
        return []
    ch = UMi(carrier_frequency=fc, o2i_model="low", ut_array=arr(), bs_array=arr(), direction="downlink",
             enable_pathloss=False, enable_shadow_fading=False)
    if model == "v2v":
        use_v2v_tables(ch._scenario)
    # the drop is drawn in the canonical direction (A->B with A < B); geoms give it
    ut = torch.tensor(np.stack([g["rx_pos"] for g in geoms])[:, None, :], dtype=torch.float32)
    bs = torch.tensor(np.stack([g["tx_pos"] for g in geoms])[:, None, :], dtype=torch.float32)
    ut[..., 2] = torch.clamp(ut[..., 2], min=1.5)     # table validity: h_UT >= 1.5 m
    bs[..., 2] = torch.clamp(bs[..., 2], min=1.5)
    zeros = torch.zeros(B, 1, 3)
    los = torch.tensor(np.array([bool(g["los"]) for g in geoms]).reshape(B, 1, 1))
    ch.set_topology(ut, bs, zeros, zeros, zeros, torch.zeros(B, 1, dtype=torch.bool), los=los)
    ch.return_rays = True
    _, _, rays = ch(num_time_samples=1, sampling_frequency=1.0)
    k_lin = ch._lsp.k_factor[:, 0, 0].numpy().astype(np.float64)
    delays = rays.delays[:, 0, 0].numpy().astype(np.float64)          # [B, N]
    powers = rays.powers[:, 0, 0].numpy().astype(np.float64)          # [B, N], sum 1
    ang = {k: getattr(rays, k)[:, 0, 0].numpy().astype(np.float64) for k in ("aoa", "aod", "zoa", "zod")}
    out = []
    for b, g in enumerate(geoms):
        keep = powers[b] > 0
        M = ang["aoa"].shape[-1]
        tau_c = np.repeat(delays[b][keep], M)
        p_ray = np.repeat(powers[b][keep] / powers[b][keep].sum(), M) / M

        def unit(az, ze):
            az, ze = az[keep].reshape(-1), ze[keep].reshape(-1)
            return np.stack([np.sin(ze) * np.cos(az), np.sin(ze) * np.sin(az), np.cos(ze)], 1)

        r_tx, r_rx = unit(ang["aod"][b], ang["zod"][b]), unit(ang["aoa"][b], ang["zoa"][b])
        phi0 = rng.uniform(0, 2 * np.pi, tau_c.size)
        out.append(Drop(bool(g["los"]), float(k_lin[b]), tau_c, p_ray, phi0, r_tx, r_rx, fc,
                        swapped=bool(g.get("swapped", False))))
    return out
