"""Procedural scenarios: random urban layouts in the scenario-file format, deterministic per seed.

``generate_scenario(seed, kind)`` returns the raw mapping that ``parse_scenario`` reads (the
same format as the shipped crossroad, plus ``streets`` and explicit tree positions), and
``write_scenario`` validates it (``somv2v.world.validate``) before writing it atomically.

Kinds: ``crossroad`` (two streets crossing at the origin), ``tjunction`` (a through street
along x and a stem to the north) and ``straight`` (one street along x).

What is drawn, per seed:
- streets: lanes per direction (1-2), lane width, parking strips, sidewalks;
- building blocks along every street side: frontage, gaps, depth, setback, height and
  material; a block that would reach into any street corridor is dropped, which leaves
  the corners of a junction open;
- trees on the sidewalks (spacing, gaps, crown size), parked vehicles on parking strips;
- traffic like the paper's Table I: six link vehicles (cars) that are in every traffic
  density, plus background vehicles (car, van, bus, truck) for medium (12) and high (20)
  density; speeds in m/snapshot and movement windows drawn in Table I's ranges, each
  vehicle on a lane centre driving with the lane's direction (right-hand traffic). A draw
  that would collide with an earlier vehicle at any snapshot is redrawn.
- 18 directed links among the six link vehicles: three pairs along each street and three
  across (for the straight street: all on the one street).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from somv2v.errors import ScenarioError
from somv2v.world.scenario import lane_offsets
from somv2v.world.validate import boxes_overlap

KINDS = ("crossroad", "tjunction", "straight")
HALF_WORLD = 150.0  # streets run to +-150 m; the ground is 320 m square like the crossroad's
SNAPSHOTS = 1500
MATERIALS = {"asphalt_concrete": {"scattering": 0.2}, "concrete": {"scattering": 0.4},
             "brick": {"scattering": 0.5}, "glass": {"scattering": 0.1}, "wood": {"scattering": 0.6},
             "metal": {"scattering": 0.2}}
FACADES = (("concrete", 0.45), ("brick", 0.3), ("glass", 0.25))
VEHICLE_TYPES = {"car": {"size": [4.5, 1.8, 1.45], "mount": [0.0, 0.0, 1.75], "material": "metal"},
                 "van": {"size": [5.5, 2.0, 2.2], "mount": [0.0, 0.0, 2.5], "material": "metal"},
                 "bus": {"size": [12.0, 2.5, 3.2], "mount": [0.0, 0.0, 3.5], "material": "metal"},
                 "truck": {"size": [8.0, 2.5, 3.0], "mount": [0.0, 0.0, 3.3], "material": "metal"}}
BACKGROUND_TYPES = (("car", 0.55), ("van", 0.2), ("bus", 0.1), ("truck", 0.15))
# Table I: the link vehicles move at 0.06-0.15 m/snapshot until snapshot 300-1500; the
# others at 0.01-0.1 m/snapshot, most of them for the whole run.
LINK_SPEED = (0.05, 0.15)
BACKGROUND_SPEED = (0.01, 0.10)
LINK_PAIRS = ((1, 2), (1, 3), (2, 3), (4, 5), (4, 6), (5, 6), (1, 4), (2, 5), (3, 6))
GAP_M = 1.0  # clearance kept between two vehicles' footprints


def _r(x: float, nd: int = 2) -> float:
    return float(round(float(x), nd))


def _choice(rng, weighted):
    names, w = zip(*weighted)
    return names[rng.choice(len(names), p=np.asarray(w) / sum(w))]


class _Layout:
    def __init__(self, rng, kind: str):
        self.rng, self.kind = rng, kind
        self.streets: list[dict] = []
        main = self._street("main", "x", -HALF_WORLD, HALF_WORLD)
        self.streets.append(main)
        if kind == "crossroad":
            self.streets.append(self._street("cross", "y", -HALF_WORLD, HALF_WORLD))
        elif kind == "tjunction":
            # The stem starts inside the main street's road so that the corridors join.
            self.streets.append(self._street("stem", "y", 0.0, HALF_WORLD))

    def _street(self, name, axis, start, stop):
        rng = self.rng
        lanes = int(rng.choice([1, 2], p=[0.35, 0.65]))
        return {"name": name, "axis": axis, "centre": 0.0, "extent": [_r(start), _r(stop)], "lanes": lanes,
                "lane_width": _r(rng.uniform(3.0, 3.8)), "parking": _r(2.2 if rng.random() < 0.5 else 0.0),
                "sidewalk": _r(rng.uniform(2.5, 5.0))}

    @staticmethod
    def road_half(st):
        return st["lanes"] * st["lane_width"] + st["parking"]

    def corridor(self, st, extra=0.0):
        h = self.road_half(st) + st["sidewalk"] + extra
        a0, a1 = st["extent"]
        if st["axis"] == "x":
            return (a0, st["centre"] - h, a1, st["centre"] + h)
        return (st["centre"] - h, a0, st["centre"] + h, a1)

    def in_corridors(self, box, extra=0.0, road_only=False):
        for st in self.streets:
            if road_only:
                h = self.road_half(st) + extra
                a0, a1 = st["extent"]
                c = (a0, -h, a1, h) if st["axis"] == "x" else (-h, a0, h, a1)
            else:
                c = self.corridor(st, extra)
            if box[0] < c[2] and c[0] < box[2] and box[1] < c[3] and c[1] < box[3]:
                return True
        return False


def _buildings(rng, lay: _Layout) -> list[dict]:
    out: list[dict] = []
    lim = HALF_WORLD - 5.0
    for st in lay.streets:
        line = lay.road_half(st) + st["sidewalk"]
        for side in (-1.0, 1.0):
            t = st["extent"][0] + rng.uniform(0, 8)
            while t < st["extent"][1]:
                front = rng.uniform(12, 45)
                depth = rng.uniform(12, 40)
                setback = rng.uniform(0.0, 4.0) if rng.random() < 0.6 else 0.0
                near = line + 0.5 + setback
                a0, a1 = t, min(t + front, lim)
                p0, p1 = sorted((side * near, side * min(near + depth, lim)))
                t = a1 + rng.uniform(3, 12)
                if a1 - a0 < 8 or p1 - p0 < 8 or a0 < -lim:
                    continue
                fp = (a0, p0, a1, p1) if st["axis"] == "x" else (p0, a0, p1, a1)
                if lay.in_corridors(fp, extra=0.5) or any(boxes_overlap(fp, b["footprint"]) for b in out):
                    continue
                h = rng.uniform(8, 40) if rng.random() < 0.85 else rng.uniform(40, 60)
                out.append({"name": f"b{len(out) + 1:02d}", "footprint": [_r(x, 1) for x in fp],
                            "height": _r(h, 1), "material": _choice(rng, FACADES)})
    return out


def _trees(rng, lay: _Layout, buildings) -> tuple[list, dict]:
    crown = _r(rng.uniform(1.2, 2.2))
    pos = []
    for st in lay.streets:
        off = lay.road_half(st) + st["sidewalk"] / 2
        spacing = rng.uniform(10, 20)
        for side in (-1.0, 1.0):
            t = st["extent"][0] + rng.uniform(0, spacing)
            while t < st["extent"][1] - 2:
                if rng.random() < 0.8:
                    a = t + rng.uniform(-1.5, 1.5)
                    x, y = (a, side * off) if st["axis"] == "x" else (side * off, a)
                    box = (x - 0.3, y - 0.3, x + 0.3, y + 0.3)
                    # Not on any road (the sidewalk of another street is fine), not in a building.
                    if (not lay.in_corridors(box, extra=crown * 0.5, road_only=True)
                            and not any(boxes_overlap(box, b["footprint"]) for b in buildings)
                            and abs(x) < HALF_WORLD - 3 and abs(y) < HALF_WORLD - 3):
                        pos.append([_r(x), _r(y)])
                t += spacing
    dims = {"trunk": {"width": 0.4, "height": _r(rng.uniform(2.5, 3.5))},
            "crown": {"radius": crown, "centre_height": _r(rng.uniform(4.5, 5.5))}}
    return pos, dims


class _Traffic:
    """Draws vehicles one at a time; a draw that collides with an earlier one is redrawn."""

    def __init__(self, rng, lay: _Layout):
        self.rng, self.lay = rng, lay
        self.snaps = np.arange(1, SNAPSHOTS + 1, dtype=float)
        self.placed: list[tuple[str, np.ndarray]] = []  # name, [S, 4] footprint boxes
        self.vehicles: dict[str, dict] = {}

    def _boxes(self, start, vel, move, size):
        k = np.clip(self.snaps, move[0], move[1]) - move[0]
        cx, cy = start[0] + vel[0] * k, start[1] + vel[1] * k
        along_x = abs(vel[0]) > 0 or (vel[0] == 0 and vel[1] == 0 and size[2] == "x")
        hx, hy = ((size[0] / 2, size[1] / 2) if along_x else (size[1] / 2, size[0] / 2))
        g = GAP_M / 2
        return np.stack([cx - hx - g, cy - hy - g, cx + hx + g, cy + hy + g], axis=1)

    def _free(self, boxes) -> bool:
        for _, b in self.placed:
            if (boxes_overlap(boxes, b)).any():
                return False
        return True

    def add(self, name, vtype, street, link: bool, tries: int = 300) -> bool:
        rng, st = self.rng, street
        length, width = VEHICLE_TYPES[vtype]["size"][:2]
        lo, hi = st["extent"]
        margin = length / 2 + 2.0
        if st["name"] == "stem":  # stay out of the through street's corridor
            lo = self.lay.road_half(self.lay.streets[0]) + self.lay.streets[0]["sidewalk"] + length / 2 + 2.0
        for _ in range(tries):
            direction = 1 if rng.random() < 0.5 else -1
            lanes = lane_offsets(st["axis"], st["lanes"], st["lane_width"], direction)
            off = lanes[int(rng.integers(len(lanes)))]
            speed = rng.uniform(*(LINK_SPEED if link else BACKGROUND_SPEED))
            if link:
                m1 = int(rng.integers(300, SNAPSHOTS + 1))
            else:
                m1 = SNAPSHOTS if rng.random() < 0.75 else int(rng.integers(300, SNAPSHOTS + 1))
            travel = speed * (m1 - 1)
            span = (hi - margin) - (lo + margin) - travel
            if span <= 0:  # too far for the street: shorten the window
                m1 = int(1 + max(0.0, (hi - lo - 2 * margin - 5.0)) / speed)
                travel = speed * (m1 - 1)
                span = (hi - margin) - (lo + margin) - travel
                if span <= 0:
                    continue
            a0 = lo + margin + rng.uniform(0, span)
            if direction < 0:
                a0 += travel
            if link and max(abs(a0), abs(a0 + direction * travel)) > 100:
                continue  # link ends stay within 100 m of the junction, like Table I's
            v = direction * speed
            start, vel = ((a0, st["centre"] + off), (v, 0.0)) if st["axis"] == "x" else ((st["centre"] + off, a0), (0.0, v))
            boxes = self._boxes(start, vel, (1, m1), (length, width, st["axis"]))
            if not self._free(boxes):
                continue
            self.placed.append((name, boxes))
            self.vehicles[name] = {"type": vtype, "start": [_r(start[0], 3), _r(start[1], 3)],
                                   "velocity": [_r(vel[0], 4), _r(vel[1], 4), 0], "move": [1, m1]}
            # Rounding must not create a collision: recompute from the rounded values.
            r = self.vehicles[name]
            self.placed[-1] = (name, self._boxes(r["start"], r["velocity"], (1, m1), (length, width, st["axis"])))
            return True
        return False

    def park(self, name, street) -> bool:
        rng, st = self.rng, street
        if st["parking"] <= 0:
            return False
        length, width = VEHICLE_TYPES["car"]["size"][:2]
        r = st["lanes"] * st["lane_width"] + st["parking"] / 2
        for _ in range(50):
            side = 1.0 if rng.random() < 0.5 else -1.0
            a = rng.uniform(st["extent"][0] + 10, st["extent"][1] - 10)
            start = (a, st["centre"] + side * r) if st["axis"] == "x" else (st["centre"] + side * r, a)
            boxes = self._boxes(start, (0.0, 0.0), (1, 1), (length, width, st["axis"]))
            box = boxes[0]
            if any(boxes_overlap(box, self.lay.corridor(o)) for o in self.lay.streets if o is not st):
                continue
            if not self._free(boxes):
                continue
            self.placed.append((name, boxes))
            self.vehicles[name] = {"type": "car", "start": [_r(start[0], 3), _r(start[1], 3)],
                                   "velocity": [0, 0, 0], "move": [1, 1],
                                   "yaw_deg": 0.0 if st["axis"] == "x" else 90.0}
            return True
        return False


def generate_scenario(seed: int, kind: str = "crossroad") -> dict:
    """The raw scenario mapping for ``seed`` and ``kind`` (deterministic)."""
    if kind not in KINDS:
        raise ScenarioError(f"scenario kind {kind!r}: expected one of {', '.join(KINDS)}")
    if not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"scenario seed must be an integer >= 0, got {seed!r}")
    for attempt in range(20):  # a layout whose traffic cannot be placed is redrawn whole
        rng = np.random.default_rng([seed, KINDS.index(kind), attempt])
        raw = _try_generate(rng, seed, kind)
        if raw is not None:
            return raw
    raise ScenarioError(f"seed {seed}, kind {kind}: could not place the traffic in 20 layouts")


def _try_generate(rng, seed: int, kind: str) -> dict | None:
    lay = _Layout(rng, kind)
    buildings = _buildings(rng, lay)
    tree_pos, tree_dims = _trees(rng, lay, buildings)
    traffic = _Traffic(rng, lay)
    main = lay.streets[0]
    other = lay.streets[1] if len(lay.streets) > 1 else main
    # Car1-Car3 on the main street, Car4-Car6 on the other (the straight street: all on it).
    for i in range(1, 7):
        st = main if i <= 3 else other
        if not traffic.add(f"Car{i}", "car", st, link=True):
            return None
    background = []
    for j in range(1, 15):
        st = lay.streets[int(rng.integers(len(lay.streets)))]
        if traffic.add(f"S{j}", _choice(rng, BACKGROUND_TYPES), st, link=False):
            background.append(f"S{j}")
    if len(background) < 10:
        return None
    parked = []
    for j in range(int(rng.integers(0, 9))):
        st = lay.streets[int(rng.integers(len(lay.streets)))]
        if traffic.park(f"P{j + 1}", st):
            parked.append(f"P{j + 1}")
    links_v = [f"Car{i}" for i in range(1, 7)]
    medium_bg = background[:6]
    street_of = {1: main["name"], 2: main["name"], 3: main["name"], 4: other["name"], 5: other["name"], 6: other["name"]}
    links = []
    for a, b in LINK_PAIRS:
        label = street_of[a] if street_of[a] == street_of[b] else "across"
        for tx, rx in ((a, b), (b, a)):
            links.append({"tx": f"Car{tx}", "rx": f"Car{rx}", "street": label})
    return {
        "name": f"{kind}_s{seed}",
        "kind": kind,
        "generator": {"seed": seed, "kind": kind, "module": "somv2v.world.generate"},
        "snapshots": SNAPSHOTS,
        "rate_hz": 10,
        "frequency_hz": 28.0e9,
        "bandwidth_hz": 2.0e9,
        "ground": {"size": [2 * HALF_WORLD + 20, 2 * HALF_WORLD + 20], "material": "asphalt_concrete"},
        "materials": MATERIALS,
        "streets": lay.streets,
        "buildings": buildings,
        "trees": {"material": "wood", "positions": tree_pos, **tree_dims},
        "vehicle_types": VEHICLE_TYPES,
        "vehicles": traffic.vehicles,
        "vtd": {"high": links_v + background + parked, "medium": links_v + medium_bg + parked,
                "low": links_v + parked},
        "links": links,
    }


def write_scenario(raw: dict, out: Path) -> Path:
    """Validate (format and physics) and write atomically; returns the path."""
    from somv2v.world.scenario import parse_scenario
    from somv2v.world.validate import check_scenario

    out = Path(out)
    text = (f"# Generated by `somv2v scenario generate --seed {raw['generator']['seed']} "
            f"--kind {raw['generator']['kind']}` (somv2v.world.generate); format: somv2v/data/crossroad.yaml.\n"
            + yaml.safe_dump(raw, sort_keys=False, default_flow_style=None, width=120))
    sc = parse_scenario(yaml.safe_load(text), out)
    check_scenario(sc)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, out)
    return out


def link_distance_range(raw: dict) -> tuple[float, float]:
    """Shortest and longest Tx-Rx distance over the run (a quick sanity figure)."""
    from somv2v.world.scenario import parse_scenario
    sc = parse_scenario(raw, Path(raw["name"] + ".yaml"))
    d = []
    for s in range(1, sc.snapshots + 1, 50):
        for ln in sc.links:
            d.append(float(np.linalg.norm(sc.vehicles[ln.tx].centre(s) - sc.vehicles[ln.rx].centre(s))))
    return min(d), max(d)


