"""Triangle meshes built from a scenario, with vehicle poses per snapshot.

One mesh set feeds both the LiDAR ray caster (``somv2v.world.lidar``) and the ray tracer
(``somv2v.world.raytrace``): the physical and the electromagnetic world align by
construction, which is what the paper's ScaR relies on.

Objects have stable names (``ground``, ``building_<name>``, ``tree_<i>``, vehicle names),
and ``World.object_names`` orders them; triangle owners and ray-traced object hits are
indices into that list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from somv2v.world.scenario import Scenario, Vehicle


@dataclass
class SceneObject:
    name: str
    mesh: trimesh.Trimesh
    material: str
    dynamic: bool = False


def box_mesh(xmin, ymin, zmin, xmax, ymax, zmax) -> trimesh.Trimesh:
    ext = (xmax - xmin, ymax - ymin, zmax - zmin)
    centre = ((xmin + xmax) / 2, (ymin + ymax) / 2, (zmin + zmax) / 2)
    return trimesh.creation.box(extents=ext, transform=trimesh.transformations.translation_matrix(centre))


def ground_mesh(size: tuple[float, float], centre: tuple[float, float] = (0.0, 0.0)) -> trimesh.Trimesh:
    sx, sy = size[0] / 2, size[1] / 2
    v = np.array([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0]], dtype=float)
    v[:, 0] += centre[0]
    v[:, 1] += centre[1]
    f = np.array([[0, 1, 2], [0, 2, 3]])  # normal +z
    return trimesh.Trimesh(v, f, process=False)


def vehicle_local_mesh(v: Vehicle) -> trimesh.Trimesh:
    """A vehicle in its own frame (x forward, y left, z up, origin at the footprint centre).

    A lower body (wheels' clearance 0.25 m) and a narrower cabin on top: enough shape for
    the LiDAR to see a car and for the ray tracer to reflect off its sides and roof.
    """
    length, width, height = v.size
    clear = 0.25
    split = clear + 0.6 * (height - clear)
    body = box_mesh(-length / 2, -width / 2, clear, length / 2, width / 2, split)
    cab_len = 0.55 * length if v.kind == "car" else 0.95 * length
    cab_x0 = -0.35 * length if v.kind == "car" else -length / 2 + 0.02 * length
    cabin = box_mesh(cab_x0, -0.47 * width, split, cab_x0 + cab_len, 0.47 * width, height)
    return trimesh.util.concatenate([body, cabin])


def pose_matrix(centre: np.ndarray, yaw: float) -> np.ndarray:
    m = trimesh.transformations.rotation_matrix(yaw, (0, 0, 1))
    m[:3, 3] = centre
    return m


class World:
    """The meshes of one scenario at one traffic density (VTD)."""

    def __init__(self, scenario: Scenario, vtd: str = "high"):
        self.scenario = scenario
        self.vtd = vtd
        self.vehicles = {v.name: v for v in scenario.vehicles_of(vtd)}
        self.static: list[SceneObject] = [
            SceneObject("ground", ground_mesh(scenario.ground_size, scenario.ground_centre), scenario.ground_material)]
        for b in scenario.buildings:
            x0, y0, x1, y1 = b.footprint
            self.static.append(SceneObject(f"building_{b.name}", box_mesh(x0, y0, 0.0, x1, y1, b.height),
                                           b.material))
        if scenario.trees is not None:
            t = scenario.trees
            for i, (x, y) in enumerate(t.positions()):
                w = t.trunk_width / 2
                trunk = box_mesh(x - w, y - w, 0.0, x + w, y + w, t.trunk_height)
                crown = trimesh.creation.icosphere(subdivisions=1, radius=t.crown_radius)
                crown.apply_translation((x, y, t.crown_height))
                self.static.append(SceneObject(f"tree_{i:03d}", trimesh.util.concatenate([trunk, crown]),
                                               t.material))
        self.vehicle_local = {n: vehicle_local_mesh(v) for n, v in self.vehicles.items()}
        self.object_names = [o.name for o in self.static] + list(self.vehicles)
        self.object_index = {n: i for i, n in enumerate(self.object_names)}
        # Static geometry concatenated once; vehicles are appended per snapshot.
        self._static_mesh = trimesh.util.concatenate([o.mesh for o in self.static])
        self._static_owner = np.concatenate(
            [np.full(len(o.mesh.faces), i, dtype=np.int32) for i, o in enumerate(self.static)])
        self._static_v = np.asarray(self._static_mesh.vertices, np.float64)
        self._static_f = np.asarray(self._static_mesh.faces, np.int64)
        self._local_vf = {n: (np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64))
                          for n, m in self.vehicle_local.items()}
        self._cache_snapshot = None
        self._cache = None

    def vehicle_mesh_at(self, name: str, snapshot: int) -> trimesh.Trimesh:
        v = self.vehicles[name]
        m = self.vehicle_local[name].copy()
        m.apply_transform(pose_matrix(v.centre(snapshot), v.yaw))
        return m

    def arrays_at(self, snapshot: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All geometry at a snapshot as (vertices [V,3], faces [F,3], owner [F]), where owner
        is each triangle's object index. Plain numpy: this runs for every LiDAR frame."""
        if self._cache_snapshot == snapshot:
            return self._cache
        verts, faces, owners = [self._static_v], [self._static_f], [self._static_owner]
        nv = len(self._static_v)
        for name, v in self.vehicles.items():
            lv, lf = self._local_vf[name]
            m = pose_matrix(v.centre(snapshot), v.yaw)
            verts.append(lv @ m[:3, :3].T + m[:3, 3])
            faces.append(lf + nv)
            owners.append(np.full(len(lf), self.object_index[name], dtype=np.int32))
            nv += len(lv)
        self._cache_snapshot = snapshot
        self._cache = (np.concatenate(verts), np.concatenate(faces), np.concatenate(owners))
        return self._cache

    def mesh_at(self, snapshot: int) -> tuple[trimesh.Trimesh, np.ndarray]:
        """All geometry at a snapshot as one trimesh and, per triangle, the index of its object."""
        v, f, owner = self.arrays_at(snapshot)
        return trimesh.Trimesh(v, f, process=False), owner

    def footprints(self) -> list[tuple[float, float, float, float]]:
        return [b.footprint for b in self.scenario.buildings]
