"""Does a coarser diffuse patch make the specular+diffuse label stable? (label study, issue 9)

Crossroad, high VTD, snapshots 400 and 1100, depth 2: the specular+diffuse label with diffuse
patches of 1, 2, 4 and 8 m, traced with the dataset's seed, another seed and 4x the rays;
prints P_reg label-vs-label and the share of non-LoS power by path kind.

    .venv/bin/python benchmarks/diffuse_patch_size.py
"""
import numpy as np
from somv2v.scar.features import extract_features, scatterer_label
from somv2v.scar.metrics import scar_metrics
from somv2v.world.dataset import BuildConfig
from somv2v.world.lidar import LidarSimulator, sensor_to_world
from somv2v.world.raytrace import RayTracer, RTConfig
from somv2v.world import scatterers as S
from somv2v.world.scenario import load_scenario
from somv2v.world.scene import World
base = BuildConfig(); sc = load_scenario(None)
res = {}
brk = np.zeros(6)
for vtd in ["high"]:
    w = World(sc, vtd); g = w.object_index["ground"]; sim = LidarSimulator(w, base.lidar, seed=0)
    snaps = [400, 1100]
    geo = {}
    for s in snaps:
        cl = {n: sensor_to_world(x.points, x.pose) for n in sc.link_vehicles() for x in [sim.scan(n, s)]}
        geo[s] = [(extract_features(cl[l.tx], cl[l.rx], w.vehicles[l.tx].mount_world(s), w.vehicles[l.rx].mount_world(s), base.features).box, w.vehicles[l.tx].mount_world(s), w.vehicles[l.rx].mount_world(s)) for l in sc.links]
    for run, (ds, fac) in {"base": (0, 1), "seed": (1, 1), "4x": (0, 4)}.items():
        rt = RayTracer(w, RTConfig(max_depth=2, samples_per_src=50000 * fac, seed=7 + ds))
        for s in snaps:
            P = rt.solve(s)
            for li, l in enumerate(sc.links):
                lp = P[l.name]; box, tx, rx = geo[s][li]
                if run == "base":
                    p = lp.power; k = lp.kind; o = lp.obj; has = k > 0
                    nl = has.any(1); spec = S.is_specular(k); gonly = ((o == g) | ~has).all(1)
                    dif = (k == 2).any(1); dground = ((k == 2) & (o == g)).any(1)
                    brk += [p[nl & spec & ~gonly].sum(), p[nl & spec & gonly].sum(), p[dif & ~dground].sum(), p[dif & dground].sum(), p[nl & ~spec & ~dif].sum(), p[nl].sum()]
                for pm in (1.0, 2.0, 4.0, 8.0):
                    pts = np.concatenate([S.scatterers_from_paths(lp, g, 64, 40.0, which="specular"), S.diffuse_patches(lp, g, 40.0, pm)[0]])
                    res.setdefault((pm, run), []).append(scatterer_label(pts, box, tx, rx, base.features)[0])
        rt.close()
boxes = np.stack([b for s in snaps for b, _, _ in geo[s]])
print("non-LoS power: specular off objects, specular ground reflection, diffuse off objects, diffuse off the ground, other:", (brk[:5] / brk[5]).round(3))
for pm in (1.0, 2.0, 4.0, 8.0):
    ref = np.stack(res[(pm, "base")])
    print(f"patch {pm:.0f} m: P_reg seed+1", round(scar_metrics(np.stack(res[(pm, "seed")]), ref, boxes)["p_reg"], 3), "4x rays", round(scar_metrics(np.stack(res[(pm, "4x")]), ref, boxes)["p_reg"], 3), "non-zero cells", round((ref > 0).mean(), 3))
