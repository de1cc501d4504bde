"""Review (measurement commands): the floor of scar.feat_frame (the whole frame's features) is below the floor of
scar.features (one pair) whenever the frame has fewer pairs than the host has cores: "a pair is one task" on one
core (runtime/bench_floor.py), so a frame of one pair cannot take less than that pair, yet on this 2-core host
the 1- and 2-link rows print scar.features floor 0.01 and scar.feat_frame floor 0.005 ms, though the measured
feat_frame of one pair is the measured features (runtime/bench_floor.py stage_floors: visits * 30 / all cores,
not at least the longest pair on one core)."""
import runtime.bench_floor as bench_floor


def test_frame_floor_is_at_least_its_one_pairs_floor(monkeypatch):
    monkeypatch.setattr(bench_floor, "_frame_sizes", lambda *a, **k: (20000.0, 1e6, 1))   # one pair of 20k points
    monkeypatch.setattr(bench_floor, "gmac_per_link", lambda model=None: None)
    peak = {"gflops": 200.0, "copy_gbs": 20.0, "cores": 2}
    fl = bench_floor.stage_floors("bag", ["car1-car2", "car2-car1"], None, None, peak, 1, 2)
    assert fl["scar.feat_frame"] >= fl["scar.features"], fl
