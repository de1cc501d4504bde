"""The baselines of the paper's Fig. 14 (Sec. VI-C), and the TR 37.885 V2V one (issue 11).

* ``RandomPositionsChannel`` -- scatterers at random statistical positions (as in the LiDAR-aided
  GBSM of Huang et al. 2024, the paper's ref. [huang2024lidar]): the number of scatterers per link is
  Poisson with the fitted mean of the training labels and their positions are uniform over the VR
  box, drawn once per link (so they stay time consistent); everything downstream (classes from the
  LiDAR maps, clusters, twin clusters, powers) is the proposed model's. It lacks exactly what the
  paper says it lacks: accurate scatterer positions and numbers.
* ``LinkChannel(consistent=False)`` -- the proposed model without time consistency (every frame
  draws its scatterers and random variables afresh, ref. [huang20213]).
* TR 38.901 UMi and TR 37.885 V2V -- ``somv2v.channel.gbsm3gpp`` (cluster drops from Sionna's
  TR 38.901 machinery, dual-mobility Doppler per ray, path sets per frame like every other model).
"""
from __future__ import annotations

import numpy as np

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
