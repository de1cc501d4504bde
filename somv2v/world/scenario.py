"""The scenario file: the world as data (streets, buildings, trees, vehicles, VTDs, links).

A scenario is a YAML file (the paper's crossroad ships as ``somv2v/data/crossroad.yaml``).
``load_scenario`` validates every field and raises ``ScenarioError`` naming the file and the
field, so a malformed file stops a command with one clear line.

Time: snapshots are numbered 1..N as in Table I; snapshot s is stamped (s - 1) / rate_hz.
Table I velocities are metres per snapshot; ``velocity_mps`` converts to m/s.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from somv2v import yaml_load
from somv2v.errors import ScenarioError

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "data" / "crossroad.yaml"


@dataclass(frozen=True)
class Building:
    name: str
    footprint: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
    height: float
    material: str


@dataclass(frozen=True)
class Trees:
    material: str
    offset: float
    spacing: float
    start: float
    stop: float
    trunk_width: float
    trunk_height: float
    crown_radius: float
    crown_height: float
    explicit: tuple[tuple[float, float], ...] | None = None  # `positions:` in the file

    def positions(self) -> np.ndarray:
        """Tree (x, y) positions: the file's list, or rows on both sides of both arms of both
        streets (the crossroad's form)."""
        if self.explicit is not None:
            return np.asarray(self.explicit, dtype=float).reshape(-1, 2)
        along = np.arange(self.start, self.stop + 1e-9, self.spacing)
        pts = []
        for d in along:
            for sign in (-1.0, 1.0):
                for side in (-1.0, 1.0):
                    pts.append((sign * d, side * self.offset))  # horizontal street
                    pts.append((side * self.offset, sign * d))  # vertical street
        return np.asarray(pts, dtype=float)


@dataclass(frozen=True)
class Vehicle:
    name: str
    kind: str
    size: tuple[float, float, float]  # length, width, height
    mount: tuple[float, float, float]  # LiDAR/antenna mount in the vehicle frame (REP 103)
    material: str
    start: tuple[float, float]
    velocity: tuple[float, float, float]  # m per snapshot (Table I)
    move_start: int
    move_end: int
    yaw: float  # rad, heading in the world frame

    def travelled(self, snapshot: int | np.ndarray) -> np.ndarray:
        """Snapshots of movement done by ``snapshot`` (clamped to the movement window)."""
        s = np.clip(np.asarray(snapshot, dtype=float), self.move_start, self.move_end)
        return s - self.move_start

    def centre(self, snapshot: int) -> np.ndarray:
        """Footprint centre on the ground (x, y, 0) at a snapshot."""
        k = float(self.travelled(snapshot))
        v = self.velocity
        return np.array([self.start[0] + v[0] * k, self.start[1] + v[1] * k, v[2] * k])

    def moving(self, snapshot: int) -> bool:
        return self.move_start <= snapshot < self.move_end

    def velocity_mps(self, snapshot: int, rate_hz: float) -> np.ndarray:
        """World-frame velocity (m/s) at a snapshot: Table I's value inside the window, else 0."""
        if not self.moving(snapshot):
            return np.zeros(3)
        return np.asarray(self.velocity, dtype=float) * rate_hz

    def mount_world(self, snapshot: int) -> np.ndarray:
        """World position of the LiDAR/antenna mount."""
        c = self.centre(snapshot)
        mx, my, mz = self.mount
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([c[0] + cy * mx - sy * my, c[1] + sy * mx + cy * my, c[2] + mz])


@dataclass(frozen=True)
class Street:
    """A straight street along the x or y axis (generated scenarios carry them; optional).

    Right-hand traffic: on an x street the +x lanes lie at y < centre; on a y street the +y
    lanes lie at x > centre. Lane i (0 = innermost) of a direction has its centre line at
    (i + 0.5) * lane_width from the street's centre line. A parking strip, where present,
    lies outside the lanes on both sides, then the sidewalk.
    """
    name: str
    axis: str  # "x" or "y"
    centre: float  # the other coordinate of the centre line
    start: float  # extent along the axis
    stop: float
    lanes: int  # per direction
    lane_width: float
    parking: float  # width of the parking strip on each side (0: none)
    sidewalk: float

    @property
    def road_half_width(self) -> float:
        return self.lanes * self.lane_width + self.parking

    @property
    def corridor_half_width(self) -> float:
        return self.road_half_width + self.sidewalk

    def lane_offsets(self, direction: int) -> list[float]:
        """Signed offsets from the centre line of the lanes that drive toward +axis (1) or -axis (-1)."""
        return lane_offsets(self.axis, self.lanes, self.lane_width, direction)


def lane_offsets(axis: str, lanes: int, lane_width: float, direction: int) -> list[float]:
    """Right-hand traffic: the +x lanes of an x street lie at y < centre, the +y lanes of a y
    street at x > centre; lane i (0 = innermost) at (i + 0.5) * lane_width from the centre line."""
    side = -1.0 if (direction > 0) == (axis == "x") else 1.0
    return [side * (i + 0.5) * lane_width for i in range(lanes)]


@dataclass(frozen=True)
class Link:
    name: str
    tx: str
    rx: str
    street: str


@dataclass(frozen=True)
class Scenario:
    path: Path
    name: str
    snapshots: int
    rate_hz: float
    frequency_hz: float
    bandwidth_hz: float
    ground_size: tuple[float, float]
    ground_material: str
    materials: dict[str, dict]
    buildings: tuple[Building, ...]
    trees: Trees | None
    vehicles: dict[str, Vehicle]
    vtd: dict[str, tuple[str, ...]]
    links: tuple[Link, ...]
    streets: tuple[Street, ...] = ()
    kind: str = "crossroad"
    raw: dict = field(repr=False, compare=False, default_factory=dict)
    ground_centre: tuple[float, float] = (0.0, 0.0)   # centre of the ground plane (x, y)

    def stamp_ns(self, snapshot: int) -> int:
        return int(round((snapshot - 1) * 1e9 / self.rate_hz))

    def vehicles_of(self, vtd: str) -> list[Vehicle]:
        if vtd not in self.vtd:
            raise ScenarioError(f"{self.path}: vtd: no traffic density named {vtd!r} "
                                f"(have {', '.join(self.vtd)})")
        return [self.vehicles[n] for n in self.vtd[vtd]]

    def link_vehicles(self) -> list[str]:
        """The vehicles that carry a link end (Car1..Car6 for the crossroad), in link order."""
        names: list[str] = []
        for ln in self.links:
            for n in (ln.tx, ln.rx):
                if n not in names:
                    names.append(n)
        return names

    def check_snapshot(self, snapshot: int) -> None:
        if not 1 <= snapshot <= self.snapshots:
            raise ScenarioError(f"{self.path}: snapshot {snapshot} is outside 1..{self.snapshots}")


# ----------------------------------------------------------------------------------------
# Validation helpers: each names the file and the dotted field path.

class _Ctx:
    def __init__(self, path: Path):
        self.path = path
        self.asked: dict[int, tuple[dict, str, set]] = {}   # id(mapping) -> (mapping, where, keys the parser read)

    def fail(self, where: str, msg: str):
        raise ScenarioError(f"{self.path}: {where}: {msg}")

    def note(self, d: dict, key: str, where: str) -> None:
        """The parser reads ``key`` of the mapping ``d`` (at ``where``): any key never noted is unknown."""
        self.asked.setdefault(id(d), (d, where, set()))[2].add(key)

    def check_unknown_keys(self) -> None:
        """A misspelt optional field fell back to its default without a word (`frequncy_hz`, `streetz`, `yaw_dg`:
        a layouts probe, 22nd session). Keys starting with `x_` are the user's own (notes, provenance)."""
        import difflib
        for d, where, keys in self.asked.values():
            for k in d:
                if k in keys or (isinstance(k, str) and k.startswith("x_")):
                    continue
                near = difflib.get_close_matches(str(k), sorted(keys), n=1)
                self.fail(f"{where}.{k}" if where else str(k),
                          "unknown field" + (f" (did you mean {near[0]!r}?)" if near else
                                             f" (known here: {', '.join(sorted(keys))}; `x_...` for your own)"))

    def get(self, d: dict, key: str, where: str, default=..., kind=None):
        if not isinstance(d, dict):
            self.fail(where, f"expected a mapping, got {type(d).__name__}")
        self.note(d, key, where)
        if key not in d:
            if default is ...:
                self.fail(f"{where}.{key}" if where else key, "missing required field")
            return default
        return self.check(d[key], f"{where}.{key}" if where else key, kind)

    def check(self, v, where: str, kind):
        if kind is None:
            return v
        if kind == "num":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                self.fail(where, f"expected a finite number, got {v!r}")
            return float(v)
        if kind == "pos":
            v = self.check(v, where, "num")
            if v <= 0:
                self.fail(where, f"must be > 0, got {v}")
            return v
        if kind == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                self.fail(where, f"expected an integer, got {v!r}")
            return v
        if kind == "str":
            if not isinstance(v, str) or not v:
                self.fail(where, f"expected a non-empty string, got {v!r}")
            return v
        if isinstance(kind, tuple) and kind[0] == "vec":
            n = kind[1]
            if not isinstance(v, (list, tuple)) or len(v) != n:
                self.fail(where, f"expected a list of {n} numbers, got {v!r}")
            return tuple(self.check(x, f"{where}[{i}]", "num") for i, x in enumerate(v))
        raise AssertionError(kind)


def valid_vehicle_name(name) -> bool:
    """Letters, digits and _: a vehicle names its topic (/<vehicle>/lidar) and one side of a link (<tx>-<rx>)."""
    return isinstance(name, str) and re.fullmatch(r"[A-Za-z0-9_]+", name) is not None


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (``None``: the shipped crossroad). A bare name, or
    somv2v/data/NAME.yaml from another directory, finds a shipped scenario (``crossroad_72``)."""
    path = Path(path) if path is not None else DEFAULT_SCENARIO
    if not path.is_file():
        shipped = DEFAULT_SCENARIO.parent / (path.name if path.suffix else path.name + ".yaml")
        if path.parent in (Path("."), Path("somv2v/data")) and shipped.is_file():
            path = shipped
        else:
            raise ScenarioError(f"{path}: no such scenario file")
    try:
        raw = yaml_load.load(path.read_text())
    except (OSError, UnicodeDecodeError) as e:   # unreadable, or not text
        raise ScenarioError(f"{path}: cannot read it as text: {e}") from None
    except yaml.YAMLError as e:
        # one line: where, and what (PyYAML's own message spans several lines with the offending source)
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        what = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ScenarioError(f"{path}: not valid YAML{where}: {what}") from None
    return parse_scenario(raw, path)


MAX_SNAPSHOTS = 10_000_000


def parse_scenario(raw: dict, path: Path) -> Scenario:
    c = _Ctx(path)
    if not isinstance(raw, dict):
        c.fail("top level", "expected a mapping of fields")
    name = c.get(raw, "name", "", kind="str")
    snapshots = c.get(raw, "snapshots", "", kind="int")
    if snapshots < 1:
        c.fail("snapshots", f"must be >= 1, got {snapshots}")
    if snapshots > MAX_SNAPSHOTS:   # the trajectories are one array per vehicle: 10^12 snapshots asked for 7 TiB
        c.fail("snapshots", f"{snapshots} is more than {MAX_SNAPSHOTS} ({MAX_SNAPSHOTS // 36_000} hours at 10 Hz)")
    rate = c.get(raw, "rate_hz", "", kind="pos")
    freq = c.get(raw, "frequency_hz", "", 28e9, kind="pos")
    bw = c.get(raw, "bandwidth_hz", "", 2e9, kind="pos")

    materials_raw = c.get(raw, "materials", "")
    if not isinstance(materials_raw, dict) or not materials_raw:
        c.fail("materials", "expected a non-empty mapping of material name -> properties")
    materials = {}
    for mname, props in materials_raw.items():
        where = f"materials.{mname}"
        s = c.get(props, "scattering", where, 0.0, kind="num")
        if not 0.0 <= s <= 1.0:
            c.fail(f"{where}.scattering", f"must be in [0, 1], got {s}")
        materials[str(mname)] = {"scattering": s}

    def material(v, where):
        m = c.check(v, where, "str")
        if m not in materials:
            c.fail(where, f"unknown material {m!r} (declared: {', '.join(materials)})")
        return m

    ground = c.get(raw, "ground", "")
    gsize = c.get(ground, "size", "ground", kind=("vec", 2))
    # the plane's centre (default the origin): a world far from it needed a ground plane reaching back to (0, 0)
    # (a layouts probe, 22nd session: 10 km of ground for streets at x = 5000 m)
    gcentre = c.get(ground, "centre", "ground", (0.0, 0.0), kind=("vec", 2))
    gmat = material(c.get(ground, "material", "ground"), "ground.material")

    buildings = []
    braw = c.get(raw, "buildings", "", [])
    if not isinstance(braw, list):
        c.fail("buildings", "expected a list")
    for i, b in enumerate(braw):
        where = f"buildings[{i}]"
        fp = c.get(b, "footprint", where, kind=("vec", 4))
        if fp[2] <= fp[0] or fp[3] <= fp[1]:
            c.fail(f"{where}.footprint", f"needs xmin < xmax and ymin < ymax, got {list(fp)}")
        buildings.append(Building(
            name=str(c.get(b, "name", where, f"building{i}")),
            footprint=fp,
            height=c.get(b, "height", where, kind="pos"),
            material=material(c.get(b, "material", where), f"{where}.material"),
        ))

    trees = None
    traw = c.get(raw, "trees", "", None)
    if traw is not None:
        trunk = c.get(traw, "trunk", "trees")
        crown = c.get(traw, "crown", "trees")
        explicit = None
        c.note(traw, "positions", "trees")
        if isinstance(traw, dict) and "positions" in traw:
            praw = traw["positions"]
            if not isinstance(praw, list):
                c.fail("trees.positions", "expected a list of [x, y]")
            explicit = tuple(c.check(q, f"trees.positions[{i}]", ("vec", 2)) for i, q in enumerate(praw))
        # The row fields (the crossroad's form) are required unless explicit positions are given.
        row = (lambda key, default: ...) if explicit is None else (lambda key, default: default)
        trees = Trees(
            material=material(c.get(traw, "material", "trees"), "trees.material"),
            offset=c.get(traw, "offset", "trees", row("offset", 1.0), kind="pos"),
            spacing=c.get(traw, "spacing", "trees", row("spacing", 1.0), kind="pos"),
            start=c.get(traw, "from", "trees", row("from", 0.0), kind="num"),
            stop=c.get(traw, "to", "trees", row("to", 0.0), kind="num"),
            explicit=explicit,
            trunk_width=c.get(trunk, "width", "trees.trunk", kind="pos"),
            trunk_height=c.get(trunk, "height", "trees.trunk", kind="pos"),
            crown_radius=c.get(crown, "radius", "trees.crown", kind="pos"),
            crown_height=c.get(crown, "centre_height", "trees.crown", kind="pos"),
        )

    types_raw = c.get(raw, "vehicle_types", "")
    if not isinstance(types_raw, dict) or not types_raw:
        c.fail("vehicle_types", "expected a non-empty mapping")
    types = {}
    for tname, t in types_raw.items():
        where = f"vehicle_types.{tname}"
        size = c.get(t, "size", where, kind=("vec", 3))
        if min(size) <= 0:
            c.fail(f"{where}.size", f"all dimensions must be > 0, got {list(size)}")
        mount = c.get(t, "mount", where, kind=("vec", 3))
        # a LiDAR on or inside its own body sees nothing (every ray hits the body it starts from, and the body's
        # returns are filtered): z = the car's height, "on the roof", gave 0 points a sweep, said nowhere (a sensor
        # review). The vehicle frame's origin is the footprint's centre on the ground.
        if abs(mount[0]) < size[0] / 2 and abs(mount[1]) < size[1] / 2 and mount[2] <= size[2]:
            c.fail(f"{where}.mount", f"{list(mount)} is on or inside the body (size {list(size)}: length, width, "
                                     f"height from the ground); a LiDAR there sees nothing: mount it above the roof, "
                                     f"e.g. z = {size[2] + 0.3:g}")
        types[str(tname)] = dict(
            size=size,
            mount=mount,
            material=material(c.get(t, "material", where), f"{where}.material"),
        )

    vraw = c.get(raw, "vehicles", "")
    if not isinstance(vraw, dict) or not vraw:
        c.fail("vehicles", "expected a non-empty mapping of vehicle name -> fields")
    vehicles = {}
    for vname, v in vraw.items():
        where = f"vehicles.{vname}"
        # a name is a topic segment (/<vehicle>/lidar) and one side of a link name (<tx>-<rx>): `car-a` made
        # `car-a-car-b` ambiguous, and the scar workers split its pairs apart (a layouts probe, 22nd session)
        if not isinstance(vname, str):   # `1:` / `on:` unquoted: YAML's int and bool, refused as if not a word
            c.fail(where, f"YAML read this name as a {type(vname).__name__} ({vname!r}): quote it, e.g. "
                          f"\"{vname}\": (names are strings of letters, digits and _)")
        if not valid_vehicle_name(vname):
            c.fail(where, "a vehicle name is letters, digits and _ only (it names topics, /<vehicle>/lidar, "
                          "and links, <tx>-<rx>)")
        tname = c.get(v, "type", where, kind="str")
        if tname not in types:
            c.fail(f"{where}.type", f"unknown vehicle type {tname!r} (declared: {', '.join(types)})")
        t = types[tname]
        start = c.get(v, "start", where, kind=("vec", 2))
        vel = c.get(v, "velocity", where, kind=("vec", 3))
        move = c.get(v, "move", where, kind=("vec", 2))
        m0, m1 = int(move[0]), int(move[1])
        if m0 != move[0] or m1 != move[1] or not 1 <= m0 <= m1 <= snapshots:
            c.fail(f"{where}.move", f"needs integers 1 <= start <= end <= {snapshots}, got {list(move)}")
        yaw_deg = c.get(v, "yaw_deg", where, None, kind="num")
        if yaw_deg is None:
            yaw = math.atan2(vel[1], vel[0]) if (vel[0] or vel[1]) else 0.0
        else:
            yaw = math.radians(yaw_deg)
        vehicles[str(vname)] = Vehicle(
            name=str(vname), kind=tname, size=t["size"], mount=t["mount"], material=t["material"],
            start=start, velocity=vel, move_start=m0, move_end=m1, yaw=yaw)

    vtd_raw = c.get(raw, "vtd", "")
    if not isinstance(vtd_raw, dict) or not vtd_raw:
        c.fail("vtd", "expected a mapping of traffic density -> list of vehicle names")
    vtd = {}
    for k, names in vtd_raw.items():
        where = f"vtd.{k}"
        if not isinstance(names, list) or not names:
            c.fail(where, "expected a non-empty list of vehicle names")
        for n in names:
            if n not in vehicles:
                c.fail(where, f"unknown vehicle {n!r}")
        if len(set(names)) != len(names):
            c.fail(where, "lists a vehicle twice")
        vtd[str(k)] = tuple(names)

    links = []
    lraw = c.get(raw, "links", "")
    if not isinstance(lraw, list) or not lraw:
        c.fail("links", "expected a non-empty list")
    for i, ln in enumerate(lraw):
        where = f"links[{i}]"
        tx = c.get(ln, "tx", where, kind="str")
        rx = c.get(ln, "rx", where, kind="str")
        for role, n in (("tx", tx), ("rx", rx)):
            if n not in vehicles:
                c.fail(f"{where}.{role}", f"unknown vehicle {n!r}")
            for k, names in vtd.items():
                if n not in names:
                    c.fail(f"{where}.{role}", f"vehicle {n!r} is not in vtd.{k}: every link "
                                               f"end must exist in every traffic density")
        if tx == rx:
            c.fail(where, f"tx and rx are the same vehicle {tx!r}")
        links.append(Link(name=f"{tx}-{rx}", tx=tx, rx=rx,
                          street=str(c.get(ln, "street", where, "unspecified"))))
    if len({ln.name for ln in links}) != len(links):
        c.fail("links", "lists the same (tx, rx) pair twice")

    streets = []
    sraw = c.get(raw, "streets", "", [])
    if not isinstance(sraw, list):
        c.fail("streets", "expected a list")
    for i, st in enumerate(sraw):
        where = f"streets[{i}]"
        axis = c.get(st, "axis", where, kind="str")
        if axis not in ("x", "y"):
            c.fail(f"{where}.axis", f"expected 'x' or 'y', got {axis!r}")
        extent = c.get(st, "extent", where, kind=("vec", 2))
        if extent[1] <= extent[0]:
            c.fail(f"{where}.extent", f"needs start < stop, got {list(extent)}")
        lanes = c.get(st, "lanes", where, kind="int")
        if lanes < 1:
            c.fail(f"{where}.lanes", f"must be >= 1, got {lanes}")
        streets.append(Street(
            name=str(c.get(st, "name", where, f"street{i}")), axis=axis,
            centre=c.get(st, "centre", where, kind="num"), start=extent[0], stop=extent[1], lanes=lanes,
            lane_width=c.get(st, "lane_width", where, kind="pos"),
            parking=c.get(st, "parking", where, 0.0, kind="num"),
            sidewalk=c.get(st, "sidewalk", where, kind="pos")))
    kind_ = str(c.get(raw, "kind", "", "crossroad", kind="str"))
    c.note(raw, "generator", "")   # provenance of a generated file (somv2v.world.generate): free-form
    c.check_unknown_keys()

    return Scenario(path=path, name=name, snapshots=snapshots, rate_hz=rate, frequency_hz=freq,
                    bandwidth_hz=bw, ground_size=gsize, ground_material=gmat, materials=materials, ground_centre=gcentre,
                    buildings=tuple(buildings), trees=trees, vehicles=vehicles, vtd=vtd,
                    links=tuple(links), streets=tuple(streets), kind=kind_, raw=raw)
