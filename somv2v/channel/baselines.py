"""The three baselines of the paper's Fig. 14 (Sec. VI-C).

* ``RandomPositionsChannel`` -- scatterers at random statistical positions (as in the LiDAR-aided
  GBSM of Huang et al. 2024, the paper's ref. [huang2024lidar]): the number of scatterers per link is
  Poisson with the fitted mean of the training labels and their positions are uniform over the VR
  box, drawn once per link (so they stay time consistent); everything downstream (classes from the
  LiDAR maps, clusters, twin clusters, powers) is the proposed model's. It lacks exactly what the
  paper says it lacks: accurate scatterer positions and numbers.
* ``LinkChannel(consistent=False)`` -- the proposed model without time consistency (every frame
  draws its scatterers and random variables afresh, ref. [huang20213]).
* ``tr38901_paths`` -- 3GPP TR 38.901 UMi street canyon, from Sionna 2.x
  (``sionna.phy.channel.tr38901.UMi``), SISO, omni antennas, pathloss and shadow fading off (the
  statistics are normalised). TR 38.901 has no V2V scenario and lets only the UT move: the Tx is
  the BS, the Rx the UT with the *relative* velocity v_R - v_T, LoS state = the proposed model's
  LiDAR LoS decision, one drop per evaluation window (no spatial consistency procedure). Needs the
  ``baselines`` extra (``pip install sionna``, which brings torch); imported only by validation.
"""
from __future__ import annotations

import numpy as np

from somv2v import FC

from .api import LinkChannel
from .params import ChannelParams
from .scatterers import LABEL_N


class RandomPositionsChannel:
    """Proposed machinery, random scatterer positions and numbers instead of the recognised map."""

    def __init__(self, params: ChannelParams | None = None, seed: int = 0, consistent: bool = True):
        self.params = params if params is not None else ChannelParams()
        rng = np.random.default_rng([seed, 0xBA5E])
        lam = float(self.params.extra.get("mean_scatterers_per_link", 30.0))
        n = int(rng.poisson(lam))
        self.u = rng.random((n, 2))      # positions in box-normalised coordinates
        self.inner = LinkChannel(self.params, seed=seed, consistent=consistent)

    def update(self, t_s, density, box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel):
        b = np.asarray(box, np.float64).reshape(-1)
        i = np.minimum((self.u[:, 0] * LABEL_N).astype(int), LABEL_N - 1)
        j = np.minimum((self.u[:, 1] * LABEL_N).astype(int), LABEL_N - 1)
        counts = np.bincount(i * LABEL_N + j, minlength=LABEL_N * LABEL_N).reshape(LABEL_N, LABEL_N)
        area = (b[2] - b[0]) * (b[3] - b[1]) / LABEL_N ** 2
        np.asarray(density, np.float64)   # same input contract as LinkChannel (checked there)
        return self.inner.update(t_s, counts / max(area, 1e-9), box, feature_maps, tx_pos, rx_pos, tx_vel, rx_vel)


class SampledPaths:
    """Path coefficients sampled in time (a 3GPP drop): ``a`` [P, T] at ``t0 + k*dt``, delays [P]."""

    def __init__(self, a, tau, t0, dt):
        self.a, self.tau, self.t0, self.dt = a, tau, t0, dt

    def tvtf(self, freqs_hz, n_t, fc=FC):
        B = np.exp(-2j * np.pi * (np.asarray(freqs_hz)[None, :] - fc) * self.tau[:, None])
        return self.a[:, :n_t].T @ B


def tr38901_paths(geoms, n_t: int, dt: float, seed: int = 0, fc: float = FC, chunk: int = 36):
    """One UMi drop per geometry; geoms = list of dict(tx_pos, rx_pos, tx_vel, rx_vel, los, t0)."""
    try:
        import torch
        import sionna.phy
        from sionna.phy.channel.tr38901 import PanelArray, UMi
    except Exception as exc:  # noqa: BLE001 - any import problem means the baseline is unavailable
        raise ImportError(f"3GPP baseline needs Sionna 2.x (pip install 'somv2v[baselines]'): {exc}") from None
    sionna.phy.config.seed = int(seed)
    torch.manual_seed(int(seed))

    def arr():
        return PanelArray(num_rows_per_panel=1, num_cols_per_panel=1, polarization="single",
                          polarization_type="V", antenna_pattern="omni", carrier_frequency=fc)

    out = []
    for s in range(0, len(geoms), chunk):
        part = geoms[s:s + chunk]
        B = len(part)
        ut = torch.tensor(np.stack([g["rx_pos"] for g in part])[:, None, :], dtype=torch.float32)
        bs = torch.tensor(np.stack([g["tx_pos"] for g in part])[:, None, :], dtype=torch.float32)
        # keep the UT a little above ground-level validity limits of the tables (h_UT >= 1.5 m)
        ut[..., 2] = torch.clamp(ut[..., 2], min=1.5)
        bs[..., 2] = torch.clamp(bs[..., 2], min=1.5)
        vel = torch.tensor(np.stack([g["rx_vel"] - g["tx_vel"] for g in part])[:, None, :], dtype=torch.float32)
        ori = torch.zeros(B, 1, 3)
        los = torch.tensor(np.array([bool(g["los"]) for g in part]).reshape(B, 1, 1))
        ch = UMi(carrier_frequency=fc, o2i_model="low", ut_array=arr(), bs_array=arr(), direction="downlink",
                 enable_pathloss=False, enable_shadow_fading=False)
        ch.set_topology(ut, bs, ori, ori, vel, torch.zeros(B, 1, dtype=torch.bool), los=los)
        a, tau = ch(num_time_samples=n_t, sampling_frequency=1.0 / dt)
        a = a[:, 0, 0, 0, 0].numpy().astype(np.complex128)
        tau = tau[:, 0, 0].numpy().astype(np.float64)
        for b in range(B):
            keep = (tau[b] < 1e-3) & (np.abs(a[b]).max(axis=1) > 0)
            out.append(SampledPaths(a[b][keep], tau[b][keep], part[b]["t0"], dt))
    return out
