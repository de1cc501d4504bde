"""Ray-traced ground truth with Sionna RT, on the same meshes the LiDAR sees.

One Sionna scene per (scenario, VTD): every object is its own shape (no merging) so that
vehicles can be moved each snapshot (``.position``) and carry their velocity
(``.velocity``) for Doppler. Each link vehicle carries an isotropic SISO transmitter and
receiver at its LiDAR mount; one ``PathSolver`` call per snapshot solves all Tx x Rx pairs,
and the links are picked out of that.

Propagation: LoS, specular reflection and diffuse scattering (the materials' scattering
coefficients come from the scenario), up to ``max_depth`` interactions. Diffraction is
off: at 28 GHz around car-sized and building edges it adds little power next to specular
and diffuse paths, and it doubles the solve time here.

Sionna RT runs on the CPU through Dr.Jit's LLVM backend, which crashes with Debian's
libLLVM 15: we point Dr.Jit at libLLVM 19 when it is installed (scripts/setup.sh does).

Gain convention (``GAIN_CONVENTION``): a stored gain is the complex *baseband* coefficient
``a * exp(-j 2 pi f_c tau)``. Sionna's ``paths.a`` is the passband coefficient: its own ``cir()``
applies the carrier term, and without it the phase of a path does not move between snapshots
when its delay does (a LoS path shortening by 0.6 ns turns by f_c * dtau = -17 cycles; ``a``
alone: 0 rad). The channel model (``somv2v.channel.cir``) uses the same baseband convention.
Datasets built before this (manifest without ``gain_convention``) hold passband gains;
``convert_gains`` turns them into baseband ones.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from somv2v.errors import SomError
from somv2v.world.scene import World

GAIN_CONVENTION = "baseband"      # stored path gains: a * exp(-j 2 pi f_c tau) (Sionna cir())
LEGACY_GAIN_CONVENTION = "passband"   # Sionna paths.a as it is (datasets without the manifest field)


def baseband_gain(a: np.ndarray, tau_s: np.ndarray, fc_hz: float) -> np.ndarray:
    """Passband coefficient ``a`` (Sionna ``paths.a``) -> baseband ``a * exp(-j 2 pi f_c tau)``.

    The carrier phase is taken modulo one cycle in float64 (f_c * tau is ~10^3 cycles)."""
    cyc = np.mod(float(fc_hz) * np.asarray(tau_s, np.float64), 1.0)
    return (np.asarray(a, np.complex128) * np.exp(-2j * np.pi * cyc)).astype(np.complex64)


_LLVM_CANDIDATES = ("/usr/lib/x86_64-linux-gnu/libLLVM-19.so", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1",
                    "/usr/lib/aarch64-linux-gnu/libLLVM-19.so")


def _import_sionna():
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        for p in _LLVM_CANDIDATES:
            if os.path.exists(p):
                os.environ["DRJIT_LIBLLVM_PATH"] = p
                break
    try:
        import mitsuba as mi  # noqa: F401
        import sionna.rt as rt
    except ImportError as e:
        raise SomError(f"ray tracing needs Sionna RT: install the `rt` extra "
                       f"(scripts/setup.sh all) [{e}]") from None
    return rt


@dataclass(frozen=True)
class RTConfig:
    max_depth: int = 2
    samples_per_src: int = 100_000
    max_num_paths_per_src: int = 200_000
    diffuse: bool = True
    seed: int = 7
    thickness_m: float = 0.2


@dataclass
class LinkPaths:
    """The ray-traced paths of one link at one snapshot (numpy, no Sionna types)."""
    delay: np.ndarray  # float64 [P], s
    gain: np.ndarray  # complex64 [P], baseband: a * exp(-j 2 pi f_c tau) (GAIN_CONVENTION)
    doppler: np.ndarray  # float32 [P], Hz
    kind: np.ndarray  # uint8 [P, D], Sionna InteractionType per interaction (0 none)
    vertices: np.ndarray  # float32 [P, D, 3]
    obj: np.ndarray  # int32 [P, D], index into World.object_names (-1 none)

    @property
    def power(self) -> np.ndarray:
        return np.abs(self.gain.astype(np.complex128)) ** 2

    @classmethod
    def of_shard_link(cls, z: dict, link: int) -> "LinkPaths":
        """Link ``link``'s paths out of a dataset shard's arrays (``path_offsets`` delimit them)."""
        sl = slice(int(z["path_offsets"][link]), int(z["path_offsets"][link + 1]))
        return cls(delay=z["path_delay"][sl], gain=z["path_gain"][sl], doppler=z["path_doppler"][sl],
                   kind=z["path_kind"][sl], vertices=z["path_vertices"][sl], obj=z["path_object"][sl])


def _write_ply(path: Path, mesh) -> None:
    v = np.asarray(mesh.vertices, dtype="<f4")
    f = np.asarray(mesh.faces, dtype="<i4")
    with open(path, "wb") as fh:
        fh.write((f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
                  "property float x\nproperty float y\nproperty float z\n"
                  f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n").encode())
        rec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rec["n"] = 3
        rec["i"] = f
        fh.write(v.tobytes())
        fh.write(rec.tobytes())


def export_mitsuba(world: World, out_dir: Path, snapshot: int = 1, thickness: float = 0.2) -> Path:
    """Write the world as a Mitsuba XML scene (one PLY per object) for Sionna RT."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "meshes").mkdir(exist_ok=True)
    sc = world.scenario
    lines = ['<scene version="2.1.0">']
    for mat, props in sc.materials.items():
        lines.append(f'  <bsdf type="itu-radio-material" id="mat-{mat}">'
                     f'<string name="type" value="{mat}"/>'
                     f'<float name="thickness" value="{thickness}"/>'
                     f'<float name="scattering_coefficient" value="{props["scattering"]}"/></bsdf>')
    objs = [(o.name, o.mesh, o.material) for o in world.static]
    objs += [(n, world.vehicle_mesh_at(n, snapshot), world.vehicles[n].material) for n in world.vehicles]
    for name, mesh, mat in objs:
        _write_ply(out_dir / "meshes" / f"{name}.ply", mesh)
        lines.append(f'  <shape type="ply" id="{name}"><string name="filename" value="meshes/{name}.ply"/>'
                     f'<boolean name="face_normals" value="true"/><ref id="mat-{mat}" name="bsdf"/></shape>')
    lines.append("</scene>")
    xml = out_dir / "scene.xml"
    xml.write_text("\n".join(lines))
    return xml


class RayTracer:
    """Sionna RT over a ``World``: ``solve(snapshot)`` -> {link name: LinkPaths}."""

    def __init__(self, world: World, config: RTConfig | None = None):
        self.world = world
        self.config = config or RTConfig()
        rt = _import_sionna()
        self._rt = rt
        self._tmp = tempfile.TemporaryDirectory(prefix="somv2v-rt-")
        xml = export_mitsuba(world, Path(self._tmp.name), snapshot=1, thickness=self.config.thickness_m)
        self.scene = rt.load_scene(str(xml), merge_shapes=False)
        sc = world.scenario
        self.scene.frequency = sc.frequency_hz
        self.scene.bandwidth = sc.bandwidth_hz
        iso = rt.PlanarArray(num_rows=1, num_cols=1, vertical_spacing=0.5, horizontal_spacing=0.5,
                             pattern="iso", polarization="V")
        self.scene.tx_array = iso
        self.scene.rx_array = iso
        self.ends = sc.link_vehicles()
        for n in self.ends:
            p = world.vehicles[n].mount_world(1)
            self.scene.add(rt.Transmitter(name=f"tx_{n}", position=[float(x) for x in p]))
            self.scene.add(rt.Receiver(name=f"rx_{n}", position=[float(x) for x in p]))
        # Sionna object ids (shape pointers as uint32) -> our object index.
        self._id_to_index = {}
        for name, obj in self.scene.objects.items():
            if name in world.object_index:
                self._id_to_index[int(obj.object_id)] = world.object_index[name]
        missing = set(world.object_names) - set(self.scene.objects)
        if missing:
            raise SomError(f"Sionna scene lost objects: {sorted(missing)[:5]}")
        self._solver = rt.PathSolver(deterministic=True)
        # Each vehicle's vertices as loaded (snapshot 1). Sionna's ``position`` setter moves a
        # mesh by adding a float32 offset to its current vertices, so after many moves the
        # vertices (and the paths) depend on the order the snapshots were solved in, and a
        # shard would differ between a process pool and Ray. Setting the vertices from this
        # copy makes every snapshot's geometry a function of the snapshot alone.
        params = self.scene.mi_scene_params
        self._vp_keys = {n: self.scene.objects[n]._mi_mesh.id() + ".vertex_positions" for n in world.vehicles}
        self._base_vertices = {n: np.array(params[k], dtype=np.float64).reshape(-1, 3)
                               for n, k in self._vp_keys.items()}

    def set_snapshot(self, snapshot: int) -> None:
        import mitsuba as mi

        w, sc = self.world, self.world.scenario
        params = self.scene.mi_scene_params
        for n, v in w.vehicles.items():
            obj = self.scene.objects[n]
            shift = v.centre(snapshot) - v.centre(1)
            params[self._vp_keys[n]] = mi.Float((self._base_vertices[n] + shift).astype(np.float32).ravel())
            obj.velocity = [float(x) for x in v.velocity_mps(snapshot, sc.rate_hz)]
        params.update()
        self.scene.scene_geometry_updated()
        for n in self.ends:
            v = w.vehicles[n]
            p = [float(x) for x in v.mount_world(snapshot)]
            vel = [float(x) for x in v.velocity_mps(snapshot, sc.rate_hz)]
            for dev in (self.scene.transmitters[f"tx_{n}"], self.scene.receivers[f"rx_{n}"]):
                dev.position = p
                dev.velocity = vel

    def solve(self, snapshot: int) -> dict[str, LinkPaths]:
        cfg = self.config
        self.set_snapshot(snapshot)
        paths = self._solver(self.scene, max_depth=cfg.max_depth, los=True, specular_reflection=True,
                             diffuse_reflection=cfg.diffuse, refraction=False, synthetic_array=True,
                             samples_per_src=cfg.samples_per_src,
                             max_num_paths_per_src=cfg.max_num_paths_per_src, seed=cfg.seed)
        a_re, a_im = (np.asarray(x) for x in paths.a)  # [rx, rx_ant, tx, tx_ant, P]
        a = (a_re + 1j * a_im)[:, 0, :, 0, :]
        tau = np.asarray(paths.tau)
        tau = tau[:, 0, :, 0, :] if tau.ndim == 5 else tau
        dop = np.asarray(paths.doppler)
        dop = dop[:, 0, :, 0, :] if dop.ndim == 5 else dop
        valid = np.asarray(paths.valid)
        valid = valid[:, 0, :, 0, :] if valid.ndim == 5 else valid
        inter = np.asarray(paths.interactions)
        inter = inter[:, :, 0, :, 0, :] if inter.ndim == 6 else inter  # [D, rx, tx, P]
        objs = np.asarray(paths.objects)
        objs = objs[:, :, 0, :, 0, :] if objs.ndim == 6 else objs
        vert = np.asarray(paths.vertices)
        vert = vert[:, :, 0, :, 0, :, :] if vert.ndim == 7 else vert  # [D, rx, tx, P, 3]
        rx_names = list(self.scene.receivers)
        tx_names = list(self.scene.transmitters)
        lookup = np.vectorize(lambda i: self._id_to_index.get(int(i), -1), otypes=[np.int32])
        out = {}
        for ln in self.world.scenario.links:
            ri, ti = rx_names.index(f"rx_{ln.rx}"), tx_names.index(f"tx_{ln.tx}")
            ok = valid[ri, ti] & (np.abs(a[ri, ti]) > 0)
            tau_l = tau[ri, ti][ok].astype(np.float64)
            k = inter[:, ri, ti][:, ok].T.astype(np.uint8)
            o = objs[:, ri, ti][:, ok].T
            o = np.where(k > 0, lookup(o) if o.size else o.astype(np.int32), -1).astype(np.int32)
            out[ln.name] = LinkPaths(
                delay=tau_l, gain=baseband_gain(a[ri, ti][ok], tau_l, self.world.scenario.frequency_hz),
                doppler=dop[ri, ti][ok].astype(np.float32), kind=k,
                vertices=np.transpose(vert[:, ri, ti][:, ok], (1, 0, 2)).astype(np.float32), obj=o)
        return out

    def close(self):
        self._tmp.cleanup()
