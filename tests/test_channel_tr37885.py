"""The TR 37.885 V2V urban tables of the 3GPP baseline, against two open implementations.

TR 37.885 itself was not at hand. Its Table 6.2.3-1 (V2V urban LoS / NLoS) is implemented in:
* ns-3, src/spectrum/model/three-gpp-channel-model.cc, ``m_scenario == "V2V-Urban"``
  (nsnam/ns-3-dev-git, commit 0243367d34ee8f30b7976a443a2dd44573b09398): exact formulas in
  log10(1 + f_GHz), pinned below as (a, c) of a*log10(1 + fc) + c;
* QuaDRiGa, quadriga_src/config/3GPP_37.885_Urban_LOS.conf and _NLOS.conf (fraunhoferhhi/QuaDRiGa,
  commit 03ce921ee35cece4b0b95453bed5b2ee74196694), which cite TR 37.885 V15.1.0 Table 6.2.3-1 and
  refit each entry to mu + gamma*log10(fc); pinned below as (mu, gamma) and compared at 28 GHz.
The earlier transcription took UMi's NLoS ASD (-0.23 log10(1+fc) + 1.53), cluster ASD (10 deg),
per-cluster shadowing (3 dB) and ZSD; both sources give other values, and these tests fail on it.
"""
import math

import pytest

from tests.conftest import HAVE_SIONNA

FC_GHZ = 28.0
L1 = math.log10(1 + FC_GHZ)

# ns-3 "V2V-Urban": (a, c) of a*log10(1+fc) + c
NS3 = {
    "los": {"muDS": (-0.2, -7.5), "sigmaDS": (0, 0.1), "muASD": (-0.1, 1.6), "sigmaASD": (0, 0.1),
            "muASA": (-0.1, 1.6), "sigmaASA": (0, 0.1), "muZSA": (-0.1, 0.73), "sigmaZSA": (-0.04, 0.34),
            "muZSD": (-0.1, 0.73), "sigmaZSD": (-0.04, 0.34)},
    "nlos": {"muDS": (-0.3, -7.0), "sigmaDS": (0, 0.28), "muASD": (-0.08, 1.81), "sigmaASD": (0.05, 0.3),
             "muASA": (-0.08, 1.81), "sigmaASA": (0.05, 0.3), "muZSA": (-0.04, 0.92), "sigmaZSA": (-0.07, 0.41),
             "muZSD": (-0.04, 0.92), "sigmaZSD": (-0.07, 0.41)},
}
NS3_SCALARS = {
    "los": {"numClusters": 12, "rTau": 3.0, "cDS": 5.0, "cASD": 17.0, "cASA": 17.0, "cZSA": 7.0, "muK": 3.48,
            "sigmaK": 2.0, "zeta": 4.0},
    "nlos": {"numClusters": 19, "rTau": 2.1, "cDS": 11.0, "cASD": 22.0, "cASA": 22.0, "cZSA": 7.0, "zeta": 4.0},
}
# QuaDRiGa 3GPP_37.885_Urban_*.conf: (mu, gamma) of mu + gamma*log10(fc); ES_D = ES_A
QUADRIGA = {
    "los": {"muDS": (-7.5516, -0.1689), "muASD": (1.5742, -0.0845), "muASA": (1.5742, -0.0845),
            "muZSA": (0.7042, -0.0845), "sigmaZSA": (0.3297, -0.0338), "muZSD": (0.7042, -0.0845),
            "sigmaZSD": (0.3297, -0.0338)},
    "nlos": {"muDS": (-6.8920, -0.2027), "sigmaDS": (0.3213, 0.1351), "muASD": (1.7893, -0.0676),
             "sigmaASD": (0.3129, 0.0422), "muASA": (1.7893, -0.0676), "sigmaASA": (0.3129, 0.0422),
             "muZSA": (0.9097, -0.0338), "sigmaZSA": (0.3919, -0.0591), "muZSD": (0.9097, -0.0338),
             "sigmaZSD": (0.3919, -0.0591)},
}
# the one entry where the two sources disagree (see gbsm3gpp's docstring): the NLoS delay spread
DISAGREE = {("nlos", "muDS"), ("nlos", "sigmaDS")}


def _table(state):
    from somv2v.channel.gbsm3gpp import V2V_URBAN_LOS, V2V_URBAN_NLOS
    return V2V_URBAN_LOS if state == "los" else V2V_URBAN_NLOS


def _ours(state, name):
    """Our value at 28 GHz; the ZSD rows come from ZSA (use_v2v_tables draws ZSD like ZSA)."""
    t = _table(state)
    key = name.replace("ZSD", "ZSA")
    return t[key + "a"] * math.log10(t[key + "b"] + FC_GHZ) + t[key + "c"]


@pytest.mark.parametrize("state", ["los", "nlos"])
def test_v2v_lsp_tables_match_ns3(state):
    for name, (a, c) in NS3[state].items():
        if (state, name) in DISAGREE:
            continue
        assert _ours(state, name) == pytest.approx(a * L1 + c, abs=1e-9), (state, name)
    t = _table(state)
    for name, want in NS3_SCALARS[state].items():
        got = t.get(name, {"cDS": t.get("cDSa", 11.0)}.get(name))   # NLoS cDS: UMi's 11 ns is kept
        assert got == pytest.approx(want), (state, name)


@pytest.mark.parametrize("state", ["los", "nlos"])
def test_v2v_lsp_tables_match_quadriga_at_28_ghz(state):
    for name, (mu, gamma) in QUADRIGA[state].items():
        want = mu + gamma * math.log10(FC_GHZ)
        assert _ours(state, name) == pytest.approx(want, abs=0.01), (state, name)   # QuaDRiGa's refit


@pytest.mark.skipif(not HAVE_SIONNA, reason="needs Sionna (the `baselines` extra)")
def test_v2v_scenario_draws_zsd_like_zsa_without_offset():
    import numpy as np
    import torch
    from sionna.phy.channel.tr38901 import PanelArray, UMi
    from somv2v.channel.gbsm3gpp import use_v2v_tables

    def arr():
        return PanelArray(num_rows_per_panel=1, num_cols_per_panel=1, polarization="single",
                          polarization_type="V", antenna_pattern="omni", carrier_frequency=FC_GHZ * 1e9)

    ch = UMi(carrier_frequency=FC_GHZ * 1e9, o2i_model="low", ut_array=arr(), bs_array=arr(),
             direction="downlink", enable_pathloss=False, enable_shadow_fading=False)
    use_v2v_tables(ch._scenario)
    ut = torch.tensor([[[30.0, 0.0, 1.75]], [[40.0, 5.0, 1.75]]])
    bs = torch.tensor([[[0.0, 0.0, 1.75]], [[0.0, 0.0, 1.75]]])
    z = torch.zeros(2, 1, 3)
    los = torch.tensor([True, False]).reshape(2, 1, 1)
    ch.set_topology(ut, bs, z, z, z, torch.zeros(2, 1, dtype=torch.bool), los=los)
    sc = ch._scenario
    mean, std = sc.lsp_log_mean[:, 0, 0].numpy(), sc.lsp_log_std[:, 0, 0].numpy()
    for b, state in enumerate(("los", "nlos")):
        a, c = NS3[state]["muZSD"]
        assert mean[b, 6] == pytest.approx(a * L1 + c, abs=1e-5)
        a, c = NS3[state]["sigmaZSD"]
        assert std[b, 6] == pytest.approx(a * L1 + c, abs=1e-5)
        a, c = NS3[state]["muASD"]
        assert mean[b, 1] == pytest.approx(a * L1 + c, abs=1e-5)
    assert np.allclose(sc.zod_offset.numpy(), 0.0)
    assert float(sc.get_param("zeta")[1, 0, 0]) == 4.0 and float(sc.get_param("cASD")[1, 0, 0]) == 22.0
