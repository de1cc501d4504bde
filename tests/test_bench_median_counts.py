"""Review (measurement commands): with an even --repeats the bench's "median of the runs" of received and of lost
are each truncated by int(): runs of 10/10 and 7/10 received give "8/10 ChannelStates, 1 lost" (8.5 -> 8 and
1.5 -> 1), counts that do not add up to the expected 10 (runtime/bench.py _median_result). Expected: the row's
received + lost == expected, as in every single run."""
from runtime.bench import _median_result, format_table


def _run(received, expected=10):
    st = {"end_to_end": {"p50": 1.0, "p90": 2.0, "p99": 3.0, "max": 4.0}}
    return {"links": 1, "expected": expected, "received": received, "lost": expected - received, "stages": st,
            "cpu_ms_per_frame": {"scar": 10.0}}


def test_median_of_two_runs_keeps_received_plus_lost_equal_to_expected():
    res = _median_result([_run(10), _run(7)])
    assert res["received"] + res["lost"] == res["expected"], format_table(res)
