"""Sionna RT ground truth: LoS delay and Doppler in closed form, scatterers on the meshes."""

import numpy as np
import pytest
import trimesh

from somv2v import C, FC
from tests.conftest import HAVE_SIONNA

pytestmark = [pytest.mark.rt, pytest.mark.skipif(not HAVE_SIONNA, reason="needs Sionna RT")]


@pytest.fixture(scope="module")
def tracer(world_low):
    from somv2v.world.raytrace import RayTracer, RTConfig
    rt = RayTracer(world_low, RTConfig(samples_per_src=20_000))
    yield rt
    rt.close()


@pytest.fixture(scope="module")
def solved(tracer):
    return tracer.solve(120)  # all six link cars are moving at snapshot 120


def test_los_delay_and_doppler_match_the_paper(world_low, solved):
    lam = C / FC
    checked = 0
    for ln in world_low.scenario.links:
        lp = solved[ln.name]
        los = np.flatnonzero((lp.kind == 0).all(1))
        if len(los) == 0:
            continue  # LoS blocked by a building on this link
        i = los[0]
        vt, vr = world_low.vehicles[ln.tx], world_low.vehicles[ln.rx]
        tx, rx = vt.mount_world(120), vr.mount_world(120)
        d = rx - tx
        assert lp.delay[i] == pytest.approx(np.linalg.norm(d) / C, rel=1e-6)
        # Paper: f_d = <D, v_T - v_R> / (lambda |D|), D from Tx to Rx.
        fd = d @ (vt.velocity_mps(120, 10) - vr.velocity_mps(120, 10)) / (lam * np.linalg.norm(d))
        assert lp.doppler[i] == pytest.approx(fd, abs=0.05 + 1e-4 * abs(fd))
        checked += 1
    assert checked >= 6
    # Car1 (east at 0.83 m/s) towards Car2 (west at 1 m/s): a clearly non-zero Doppler.
    lp = solved["Car1-Car2"]
    assert abs(lp.doppler[(lp.kind == 0).all(1)][0]) > 100


def test_scatterers_lie_on_meshes_and_never_on_the_ground(world_low, solved):
    from somv2v.world.scatterers import scatterers_from_paths
    mesh, owner = world_low.mesh_at(120)
    ground = world_low.object_index["ground"]
    for name in ("Car1-Car3", "Car4-Car6", "Car3-Car6"):
        sc = scatterers_from_paths(solved[name], ground_index=ground, which="all")
        assert 5 <= len(sc) <= 64 * 2
        spec = scatterers_from_paths(solved[name], ground_index=ground)  # a subset of those points
        assert len(spec) >= 1 and all((np.abs(sc - p).max(1) == 0).any() for p in spec)
        sc = np.concatenate([sc, spec])
        _, dist, tri = trimesh.proximity.closest_point(mesh, sc.astype(float))
        assert dist.max() < 0.02
        assert not np.any(owner[tri] == ground) or np.all(sc[owner[tri] == ground][:, 2] > 0.05)


def test_moving_a_vehicle_moves_its_mesh_in_sionna(world_low, tracer):
    tracer.set_snapshot(400)
    obj = tracer.scene.objects["Car5"]
    want = world_low.vehicle_mesh_at("Car5", 400).bounds.mean(axis=0)
    assert np.allclose(np.array(obj.position).ravel(), want, atol=1e-3)
    assert np.allclose(np.array(obj.velocity).ravel(), [0, -1.5, 0], atol=1e-6)


def test_rt_phase_evolves_by_the_carrier_times_the_delay_change(world_low, tracer, solved):
    """Issue 11: stored gains are baseband, a*exp(-j 2 pi fc tau): between snapshots the LoS phase
    turns by -2 pi fc dtau (Sionna's passband ``a`` alone does not turn at all)."""
    nxt = tracer.solve(121)
    resid, power = [], []
    for ln in world_low.scenario.links:
        a, b = solved[ln.name], nxt[ln.name]
        la, lb = np.flatnonzero((a.kind == 0).all(1)), np.flatnonzero((b.kind == 0).all(1))
        if len(la) == 0 or len(lb) == 0:
            continue
        ga, gb = complex(a.gain[la[0]]), complex(b.gain[lb[0]])
        dtau = b.delay[lb[0]] - a.delay[la[0]]
        want = -2 * np.pi * FC * dtau
        resid.append(abs(np.angle(gb / ga * np.exp(-1j * want))))
        power.append(abs(np.angle(np.exp(1j * want))))    # how far the expected turn is from 0 mod 2 pi
    assert len(resid) >= 6
    assert max(resid) < 0.05
    assert max(power) > 0.5   # the check has power: a frozen phase would miss by more than 0.5 rad
