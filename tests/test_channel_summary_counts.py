"""benchmarks/channel_summary.py counts the goals the README quotes ("met in N of 15") from the error tables."""
import json

from tests.benchmark_scripts import load_benchmark


def _model(d_rmse, d_w1, se=0.01):
    return {"d_rmse": d_rmse, "d_rmse_se": se, "d_w1": d_w1, "d_w1_se": se}


def _set(rmse_beyond, lowest_rmse, tacf, d_lidar, d_random):
    goals = {"rmse_beyond_se": rmse_beyond, "lowest_rmse": lowest_rmse, "w1_beyond_se": False, "lowest_w1": True,
             "tacf20_within_0.05": tacf, "dspread_within_10pct": True}
    return {"views": {"sub": {
        "goals": goals,
        "proposed_lidar": _model(d_lidar, 0.0, se=0.005),
        "3gpp_38901": _model(0.05, 3.0), "3gpp_37885": _model(0.005, 3.0),      # beyond / within the SE
        "random_positions": _model(d_random, 3.0), "no_consistency": _model(0.0, 0.005)}}}


def test_goal_counts_count_each_goal_and_each_baseline(tmp_path):
    p = tmp_path / "t.json"
    p.write_text(json.dumps({"sets": {"high": _set(True, True, True, -0.02, -0.02), "low": _set(False, True, False, 0.001, -0.005)}}))
    out = load_benchmark("channel_summary").goal_counts([f"x={p}"])
    assert "lowest TACF RMSE beyond the SE: 1 of 2 (lowest, within the SE: 1 more)" in out
    assert "lowest DPSD W1 beyond the SE: 0 of 2 (lowest, within the SE: 2 more)" in out
    assert "|TACF| at 20 ms within 0.05 of the RT: 1 of 2" in out
    assert "RMS Doppler spread within 10 %: 2 of 2" in out
    assert "TR 38.901 UMi: TACF RMSE 2 / 0 / 0 / 0, DPSD W1 2 / 0 / 0 / 0" in out
    assert "TR 37.885 V2V: TACF RMSE 0 / 2 / 0 / 0" in out
    assert "random positions: TACF RMSE 0 / 0 / 1 / 1" in out     # worse within the SE, worse beyond it
    # an exact tie is neither better nor worse (it was counted as worse)
    assert "no time consistency: TACF RMSE 0 / 0 / 0 / 0 (ties 2), DPSD W1 0 / 2 / 0 / 0" in out
    assert "-0.020 to +0.001; beyond the SE: better in 1, worse in 0 of 2" in out
