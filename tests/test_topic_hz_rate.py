"""Review of the ops CLI: `topic hz` on a steady 10 Hz stream.

`hz` prints messages-counted / seconds-since-the-last-print. Its windows end on a 0.1 s poll, not on a message, so a
window holds one message more or less than the rate gives: a steady 10 Hz publisher (and lidar_sim's /Car1/lidar,
checked live) shows 6.68, 13.31, 8.35, 11.98 Hz with `--window 0.25` and 10.98 / 10.64 Hz at the default window.
`ros2 topic hz` reports 1 / the mean interval between the messages of its window: 10.0.
"""
import re

from runtime.cli import main as cli_main
from tests.bus_talker import talker

TOPIC = "/review/steady"


def test_hz_of_a_steady_10hz_stream_says_10hz_in_short_windows(bus, capsys):
    with talker(TOPIC, 10.0):
        assert cli_main(["topic", "hz", TOPIC, "--window", "0.25", "--duration", "4"]) == 0
    out = capsys.readouterr().out
    rates = [float(x) for x in re.findall(r": ([0-9.]+) Hz", out)]
    steady = rates[2:]   # the first windows: while the subscription connects
    assert len(steady) >= 5, out
    assert all(8.5 <= r <= 11.5 for r in steady), out
