"""Review of the ops CLI: `topic hz --duration S` shorter than the window prints nothing.

`--duration` is "stop after S seconds"; the loop stops before the window's print, so `hz T --duration 0.6` (window 1)
exits 0 having printed no rate at all, and `--duration 3` prints two lines (the third second's messages are never
reported). Expected: the messages counted before the stop are reported (a last, partial window).
"""
from runtime.cli import main as cli_main
from tests.bus_talker import talker

TOPIC = "/review/duration"


def test_hz_with_a_duration_shorter_than_the_window_reports_a_rate(bus, capsys):
    with talker(TOPIC, 50.0):
        assert cli_main(["topic", "hz", TOPIC, "--duration", "0.6"]) == 0
    out = capsys.readouterr().out
    assert f"{TOPIC}: " in out and " Hz" in out, repr(out)
