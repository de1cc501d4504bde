"""runtime.offline applies the nodes' content checks (a channel review, 31st session): one scan with a NaN
velocity stopped the whole run with a ChannelInputError, and one at 200 m/s (the live limit is 150) was modelled,
with Dopplers of 18.8 kHz. Live, scar rejects both, counts them, and goes on."""
import dataclasses

import numpy as np
import pytest

from . import io_fixtures as fx

pytest.importorskip("onnxruntime")


def test_offline_counts_and_skips_what_the_nodes_would_reject():
    from nodes.lidar_sim import to_msg
    from runtime.offline import process_scans
    nat = fx.simulated(("Car1", "Car2"), 4)
    scans = [to_msg(s, k) for v in nat for k, s in enumerate(nat[v])]
    bad = {(1, "Car1"): np.array([np.nan, 0.0, 0.0]), (2, "Car2"): np.array([200.0, 0.0, 0.0])}
    for i, s in enumerate(scans):
        v = bad.get((s.snapshot, s.vehicle))
        if v is not None:
            scans[i] = dataclasses.replace(s, velocity=v)
    counters = {}
    rows = list(process_scans(scans, ["Car1-Car2", "Car2-Car1"], counters=counters))
    assert counters["rejected"] == 2 and counters["withheld"] == 0
    states = [m for t, m in rows if t.endswith("/channel")]
    assert len(states) == 2 * 2          # the frames without a bad scan, both links
    assert all(np.isfinite(m.doppler_hz).all() and np.abs(m.doppler_hz).max() < 1e4 for m in states)
    assert sum(t.endswith("/lidar") for t, _ in rows) == len(scans) - 2


def test_offline_pairs_scans_as_scar_does():
    """The re-read of the change: live scar paired two vehicles 7 ms apart, offline (exact stamps) gave none."""
    from nodes.lidar_sim import to_msg
    from nodes.scar import pair_frames
    from runtime.offline import process_scans
    nat = fx.simulated(("Car1", "Car2"), 4)
    scans = [to_msg(s, k) for v in nat for k, s in enumerate(nat[v])]
    for i, s in enumerate(scans):
        if s.vehicle == "Car2":
            scans[i] = dataclasses.replace(s, header=dataclasses.replace(s.header, stamp_ns=s.header.stamp_ns + 7_000_000))
    rows = list(process_scans(scans, ["Car1-Car2", "Car2-Car1"]))
    states = [m for t, m in rows if t.endswith("/channel")]
    assert len(states) == 4 * 2
    assert {m.header.stamp_ns for m in states} == {s.header.stamp_ns for s in scans if s.vehicle == "Car1"}
    # 30 ms apart: beyond the tolerance, no frame of two
    far = [dataclasses.replace(s, header=dataclasses.replace(s.header, stamp_ns=s.header.stamp_ns + 23_000_000))
           if s.vehicle == "Car2" else s for s in scans]
    assert all(len(f) == 1 for f in pair_frames(far).values())
