"""Physical validity of a scenario: what `parse_scenario` cannot see field by field.

- No two vehicles of a traffic density overlap at any snapshot (footprints, every snapshot).
- No vehicle overlaps a building footprint or a tree trunk at any snapshot.
- Where the file describes its streets (generated scenarios do): every moving vehicle stays
  on a lane centre of a street, heading along that lane's direction, and parked vehicles
  stand on a parking strip or a lane; no building reaches into a street corridor.
- Every vehicle stays on the ground plane.

``scenario_problems`` lists what is wrong; ``check_scenario`` raises ``ScenarioError`` with
the first problems, naming the file.
"""

from __future__ import annotations

import math

import numpy as np

from somv2v.errors import ScenarioError
from somv2v.world.scenario import Scenario, Street, Vehicle

LANE_TOL_M = 0.3  # a vehicle's centre may sit this far off its lane's centre line


def footprint_half(v: Vehicle) -> tuple[float, float]:
    """Half extents (x, y) of the axis-aligned box around a vehicle's footprint."""
    length, width = v.size[0], v.size[1]
    c, s = abs(math.cos(v.yaw)), abs(math.sin(v.yaw))
    return (length * c + width * s) / 2, (length * s + width * c) / 2


def footprint_boxes(sc: Scenario, names: list[str], snapshots: np.ndarray) -> np.ndarray:
    """[V, S, 4] (xmin, ymin, xmax, ymax) of each vehicle's footprint at each snapshot."""
    out = np.empty((len(names), len(snapshots), 4))
    for i, n in enumerate(names):
        v = sc.vehicles[n]
        k = v.travelled(snapshots)
        cx = v.start[0] + v.velocity[0] * k
        cy = v.start[1] + v.velocity[1] * k
        hx, hy = footprint_half(v)
        out[i] = np.stack([cx - hx, cy - hy, cx + hx, cy + hy], axis=1)
    return out


def boxes_overlap(a, b) -> np.ndarray:
    """Do boxes (..., xmin, ymin, xmax, ymax) overlap (touching is not overlapping)? Broadcasts."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return (a[..., 0] < b[..., 2]) & (b[..., 0] < a[..., 2]) & (a[..., 1] < b[..., 3]) & (b[..., 1] < a[..., 3])


def oriented_overlap(ca, yaw_a: float, half_a, cb, yaw_b: float, half_b) -> np.ndarray:
    """Do two rotated rectangles overlap (separating axis test; touching is not overlapping)? ``ca``, ``cb``:
    centres [..., 2]; ``half_*``: (half length, half width). The axis-aligned boxes of two cars at 45 degrees
    overlapped in neighbouring lanes 1.5 m apart (a layouts probe, 22nd session), so the boxes only pre-filter."""
    d = np.asarray(cb, float) - np.asarray(ca, float)
    axes_a = np.array([[math.cos(yaw_a), math.sin(yaw_a)], [-math.sin(yaw_a), math.cos(yaw_a)]])
    axes_b = np.array([[math.cos(yaw_b), math.sin(yaw_b)], [-math.sin(yaw_b), math.cos(yaw_b)]])
    apart = np.zeros(d.shape[:-1], bool)
    for ax in np.vstack([axes_a, axes_b]):
        ra = half_a[0] * abs(axes_a[0] @ ax) + half_a[1] * abs(axes_a[1] @ ax)
        rb = half_b[0] * abs(axes_b[0] @ ax) + half_b[1] * abs(axes_b[1] @ ax)
        apart |= np.abs(d @ ax) >= ra + rb
    return ~apart


def _centres(boxes: np.ndarray) -> np.ndarray:
    return np.stack([(boxes[..., 0] + boxes[..., 2]) / 2, (boxes[..., 1] + boxes[..., 3]) / 2], axis=-1)


def _half(v: Vehicle) -> tuple[float, float]:
    return v.size[0] / 2, v.size[1] / 2


def _static_boxes(sc: Scenario) -> list[tuple[str, np.ndarray]]:
    out = [(f"building {b.name}", np.asarray(b.footprint, float)) for b in sc.buildings]
    if sc.trees is not None:
        w = sc.trees.trunk_width / 2
        for i, (x, y) in enumerate(sc.trees.positions()):
            out.append((f"tree {i}", np.array([x - w, y - w, x + w, y + w])))
    return out


def _on_lane(st: Street, v: Vehicle, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """[S] bool: at each snapshot, is the vehicle on a lane (or, standing, a parking spot) of this street?"""
    along, across = (x, y) if st.axis == "x" else (y, x)
    inside = (along >= st.start - 1e-6) & (along <= st.stop + 1e-6)
    vel = v.velocity[0] if st.axis == "x" else v.velocity[1]
    other = v.velocity[1] if st.axis == "x" else v.velocity[0]
    off = across - st.centre
    if vel == 0 and other == 0:  # parked or standing: a lane or the parking strip
        spots = st.lane_offsets(1) + st.lane_offsets(-1)
        if st.parking > 0:
            r = st.lanes * st.lane_width + st.parking / 2
            spots += [r, -r]
        return inside & (np.min(np.abs(off[:, None] - np.asarray(spots)[None]), axis=1) <= LANE_TOL_M)
    if other != 0:
        return np.zeros_like(inside)
    lanes = np.asarray(st.lane_offsets(1 if vel > 0 else -1))
    return inside & (np.min(np.abs(off[:, None] - lanes[None]), axis=1) <= LANE_TOL_M)


def scenario_problems(sc: Scenario, step: int = 1, limit: int = 20) -> list[str]:
    """Everything physically wrong with a scenario (checked every ``step`` snapshots)."""
    snaps = np.arange(1, sc.snapshots + 1, step)
    if snaps[-1] != sc.snapshots:
        snaps = np.append(snaps, sc.snapshots)
    problems: list[str] = []
    names = list(sc.vehicles)
    boxes = footprint_boxes(sc, names, snaps)
    idx = {n: i for i, n in enumerate(names)}
    seen: set[tuple[str, str]] = set()
    for vtd, members in sc.vtd.items():
        ii = [idx[n] for n in members]
        b = boxes[ii]
        ov = boxes_overlap(b[:, None], b[None, :])  # [V, V, S]: the boxes around the footprints
        for a, c in zip(*np.nonzero(np.triu(ov.any(2), 1))):
            pair = tuple(sorted((members[a], members[c])))
            if pair in seen:
                continue
            va, vc = sc.vehicles[members[a]], sc.vehicles[members[c]]
            if va.yaw % (math.pi / 2) or vc.yaw % (math.pi / 2):   # a rotated footprint: its box is wider than it
                ov[a, c] &= oriented_overlap(_centres(b[a]), va.yaw, _half(va), _centres(b[c]), vc.yaw, _half(vc))
                if not ov[a, c].any():
                    continue
            seen.add(pair)
            s = int(snaps[np.argmax(ov[a, c])])
            problems.append(f"vehicles {pair[0]} and {pair[1]} overlap at snapshot {s} (vtd {vtd})")
    # the static objects among themselves: two buildings on one footprint, a trunk inside a building (the help
    # says "no overlaps"; only the vehicles were checked: a launch review). Trees among trees are a row's business.
    static = _static_boxes(sc)
    nb = len(sc.buildings)
    if static:
        fps = np.array([fp for _, fp in static])
        ov = boxes_overlap(fps[:nb, None], fps[None, :])   # [buildings, all]
        for a, c in zip(*np.nonzero(ov)):
            if c > a:   # each pair once; a building against itself is not a pair
                problems.append(f"{static[a][0]} overlaps {static[c][0]}")
    gx, gy = sc.ground_size[0] / 2, sc.ground_size[1] / 2
    ox, oy = sc.ground_centre
    for name, fp in static:
        hit = boxes_overlap(boxes, fp[None, None, :])
        for vi in np.flatnonzero(hit.any(1)):
            v = sc.vehicles[names[vi]]
            if v.yaw % (math.pi / 2):
                hit[vi] &= oriented_overlap(_centres(boxes[vi]), v.yaw, _half(v), _centres(fp), 0.0,
                                            ((fp[2] - fp[0]) / 2, (fp[3] - fp[1]) / 2))
                if not hit[vi].any():
                    continue
            problems.append(f"vehicle {names[vi]} overlaps {name} at snapshot {int(snaps[np.argmax(hit[vi])])}")
    off = (boxes[..., 0] < ox - gx) | (boxes[..., 2] > ox + gx) | (boxes[..., 1] < oy - gy) | (boxes[..., 3] > oy + gy)
    for vi in np.flatnonzero(off.any(1)):
        problems.append(f"vehicle {names[vi]} leaves the ground plane at snapshot {int(snaps[np.argmax(off[vi])])}")
    if sc.streets:
        for vi, n in enumerate(names):
            v = sc.vehicles[n]
            x, y = _centres(boxes[vi]).T
            # one street for the whole run (a vehicle does not change streets); name where it leaves the best one
            # (the start was named even for a car that left its street at snapshot 350: a layouts probe)
            on = [_on_lane(st, v, x, y) for st in sc.streets]
            if not any(o.all() for o in on):
                best = max(on, key=lambda o: int(np.argmin(o)) if not o.all() else len(o))
                k = int(np.argmin(best))
                where = "at its start" if k == 0 else f"from snapshot {int(snaps[k])}"
                problems.append(f"vehicle {n} is not on a lane of any street {where} (start {list(v.start)}, "
                                f"velocity {list(v.velocity)})")
        for b in sc.buildings:
            x0, y0, x1, y1 = b.footprint
            for st in sc.streets:
                h = st.corridor_half_width
                corr = ((st.start, st.centre - h, st.stop, st.centre + h) if st.axis == "x"
                        else (st.centre - h, st.start, st.centre + h, st.stop))
                if x0 < corr[2] and corr[0] < x1 and y0 < corr[3] and corr[1] < y1:
                    problems.append(f"building {b.name} reaches into street {st.name}")
    return problems[:limit]


def check_scenario(sc: Scenario, step: int = 1) -> None:
    problems = scenario_problems(sc, step)
    if problems:
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        raise ScenarioError(f"{sc.path}: {'; '.join(problems[:3])}{more}")
