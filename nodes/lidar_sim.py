"""lidar_sim node: the scenario world -> one LidarScan topic per vehicle (/<vehicle>/lidar).

Parameters: scenario (path; null = the shipped crossroad), vtd (high), vehicles ("links" =
the vehicles of the links, "all" = every vehicle of the VTD, or a list), rate_hz (10 on the
wall clock; 0 = as fast as possible), first_snapshot (1), frames (0 = to the end),
loop (true), seed (0), wait_subscribers (false), nice (10), lead_ms (0 = auto).
All vehicles of a snapshot are scanned ahead of their due time, then published together.
The simulator stands in for the sensors, so it must not take the cores from the pipeline it
feeds (issue 13). Scar and channel work on a frame right after it is published, so the
simulator scans the next one as late as it safely can: it starts ``lead_ms`` before the frame
is due (auto: twice the slowest of its last 10 sweeps + 10 ms, at most one period; the first
sweep at once), and it runs at a lower CPU priority (``nice``, added to the process's own;
0 = unchanged) so that the scheduler gives the pipeline the cores first where they still meet.
"""
from __future__ import annotations

import collections
import logging
import time

import msgs

from runtime.pacing import lead_param, lead_s, spin_until
from runtime.params import apply_nice, check_known, get, params_checked
from runtime.transport import Node

log = logging.getLogger("lidar_sim")
KNOWN = {"scenario", "vtd", "vehicles", "rate_hz", "first_snapshot", "frames", "loop", "seed", "wait_subscribers",
         "nice", "lead_ms"}


def scan_lead(recent_s, rate_hz: float, lead_ms: float = 0.0) -> float:
    """Seconds before a frame's due time at which its sweep starts (runtime.pacing.lead_s): never more
    than one period (then the sweep follows the last publication at once, as with no recent sweep)."""
    return lead_s(recent_s, 1.0 / rate_hz, lead_ms)


def to_msg(scan, seq: int, stamp_shift_ns: int = 0) -> msgs.LidarScan:
    """somv2v.world.lidar.LidarScan -> the wire message."""
    return msgs.LidarScan(msgs.Header(int(scan.stamp_ns) + stamp_shift_ns, seq, scan.vehicle, 0), scan.vehicle,
                          int(scan.snapshot), scan.pose, scan.velocity, scan.points)


class Sim:
    """The world and its LiDAR simulator for a set of vehicles (pure: no transport)."""

    def __init__(self, scenario=None, vtd="high", vehicles="links", seed=0):
        from somv2v.errors import SomError
        from somv2v.world.lidar import LidarSimulator
        from somv2v.world.scenario import load_scenario
        from somv2v.world.scene import World
        self.scenario = load_scenario(scenario)
        self.world = World(self.scenario, vtd)
        in_vtd = list(self.scenario.vtd[vtd]) if vtd in self.scenario.vtd else []
        if vehicles == "links":
            self.vehicles = self.scenario.link_vehicles()
        elif vehicles == "all":
            self.vehicles = in_vtd
        elif isinstance(vehicles, list):
            self.vehicles = list(vehicles)
            twice = sorted({v for v in vehicles if vehicles.count(v) > 1})
            if twice or not vehicles:   # [Car1, Car1] sent two scans a frame, seq repeated; [] sent nothing (a review)
                raise SomError(f"lidar_sim: vehicles {vehicles!r}: " + (f"{', '.join(map(str, twice))} listed twice"
                                                                        if twice else "give at least one vehicle"))
        else:
            raise SomError(f"lidar_sim: vehicles {vehicles!r} should be links, all or a list of names")
        missing = [v for v in self.vehicles if v not in self.world.vehicles]
        if missing:
            raise SomError(f"lidar_sim: vehicle(s) {missing} are not in VTD {vtd!r} of {self.scenario.path}")
        self.sim = LidarSimulator(self.world, seed=seed)

    def scans(self, snapshot: int):
        return [self.sim.scan(v, snapshot) for v in self.vehicles]


def bag_span(scenario, seconds: float, first_snapshot: int) -> tuple[int, int]:
    """(frames that ``seconds`` asks for at the scenario's rate, the last snapshot written from
    ``first_snapshot``: cut at the scenario's end). `bag sim` checks and reports what simulate_to_bag writes."""
    frames = int(round(seconds * scenario.rate_hz))
    return frames, min(scenario.snapshots, first_snapshot + frames - 1)


def simulate_to_bag(output, seconds=12.0, vtd="high", scenario=None, vehicles=None, first_snapshot=1,
                    progress=False) -> int:
    """Write a bag of simulated scans directly (publish_time = stamp): the input of replay tests. Written under a
    temporary name beside ``output`` and moved over it when complete: Ctrl-C left a bag of the first 24 of 1000
    snapshots that looked complete, and with --force the old bag was gone first (a CLI probe, 23rd session)."""
    import os
    import tempfile
    from pathlib import Path

    from runtime.bag import BagWriter, finish_output
    sim = Sim(scenario, vtd, vehicles or "links")
    sim.scenario.check_snapshot(first_snapshot)   # past the end wrote an empty bag (a probe, twentieth session)
    _, last = bag_span(sim.scenario, seconds, first_snapshot)
    n = 0
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    os.close(fd)
    from tqdm import tqdm
    try:
        with BagWriter(tmp) as w:
            snaps = range(first_snapshot, last + 1)
            for seq, snap in enumerate(tqdm(snaps, desc="sweeps", unit="frame", disable=not progress,
                                            mininterval=0.5)):
                for scan in sim.scans(snap):
                    w.write_message(f"/{scan.vehicle}/lidar", to_msg(scan, seq))
                    n += 1
        finish_output(tmp, out)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        if exc.filename is None:   # a write that failed (a full disk) named no file: "No space left on device"
            raise OSError(exc.errno, exc.strerror or str(exc), str(out)) from None
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return n


def main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    apply_nice(params, 10, name)
    sim = Sim(get(params, "scenario", None, str, name), get(params, "vtd", "high", str, name),
              get(params, "vehicles", "links", (str, list), name), get(params, "seed", 0, int, name, lo=0))
    rate = get(params, "rate_hz", sim.scenario.rate_hz, float, name, lo=0, hi=1000)   # 0: as fast as possible
    first = get(params, "first_snapshot", 1, int, name)
    frames = get(params, "frames", 0, int, name, lo=0)   # 0: to the end (-5 was taken as that too)
    lead_ms = lead_param(params, name)
    loop = get(params, "loop", True, bool, name)
    last = sim.scenario.snapshots if frames <= 0 else min(sim.scenario.snapshots, first + frames - 1)
    sim.scenario.check_snapshot(first)
    wait = get(params, "wait_subscribers", False, bool, name)
    params_checked()
    node = Node(name, remaps)
    pubs = {v: node.advertise(f"/{v}/lidar", "LidarScan") for v in sim.vehicles}
    length_ns = int(round((last - first + 1) * 1e9 / sim.scenario.rate_hz))
    try:
        if wait:
            node.wait_for_subscribers(timeout_s=30, should_stop=should_stop)
        log.info("%d vehicles at %s Hz, snapshots %d..%d%s", len(sim.vehicles), rate or "max", first, last,
                 " (loop)" if loop else "")
        seq, shift, t0, late = 0, 0, time.monotonic(), 0
        recent = collections.deque(maxlen=10)   # wall seconds of the last sweeps
        while not should_stop():
            for snap in range(first, last + 1):
                if should_stop():
                    break
                if rate > 0:   # while the pipeline works on the frame just published, wait
                    spin_until(node, t0 + seq / rate - scan_lead(recent, rate, lead_ms), should_stop)
                s0 = time.monotonic()
                out = [to_msg(s, seq, shift) for s in sim.scans(snap)]
                recent.append(time.monotonic() - s0)
                if rate > 0:
                    due = t0 + seq / rate
                    if time.monotonic() > due + 0.5 / rate:
                        late += 1
                        if late in (1, 10) or late % 100 == 0:
                            log.warning("simulation is slower than %s Hz (%d late frames)", rate, late)
                        t0 = time.monotonic() - seq / rate  # re-anchor instead of bursting to catch up
                    spin_until(node, due, should_stop)
                for m in out:
                    pubs[m.vehicle].publish(m)
                node.spin_once(0)
                seq += 1
            if not loop:
                break
            shift += length_ns
    finally:
        node.close()
