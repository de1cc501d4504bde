"""Review of the ops CLI: `topic hz` / `topic echo` of a relative topic name.

`topic info links/A-B/channel` takes a relative name as the root namespace's (docs/streaming.md, tests/test_cli_node.py),
and so does Node.subscribe (transport.full_name). `topic hz links/A-B/channel` subscribes to /links/A-B/channel, then
counts the message under the name as typed: KeyError '/links/A-B/channel', a traceback. `topic echo` of the same name
prints the messages but first warns that there is no publisher of it.
"""
from runtime.cli import main as cli_main
from tests.bus_talker import talker

TOPIC = "/links/A-B/channel"


def _with_publisher(fn):
    with talker(TOPIC, 20.0):
        return fn()


def test_hz_of_a_relative_name_reports_its_rate(bus, capsys):
    rc = _with_publisher(lambda: cli_main(["topic", "hz", TOPIC.lstrip("/"), "--duration", "2.5"]))
    out = capsys.readouterr().out
    assert rc == 0 and "Hz" in out, out


def test_echo_of_a_relative_name_does_not_say_there_is_no_publisher(bus, capsys):
    rc = _with_publisher(lambda: cli_main(["topic", "echo", TOPIC.lstrip("/"), "-n", "1", "--timeout", "5"]))
    cap = capsys.readouterr()
    assert rc == 0 and "--- /links/A-B/channel" in cap.out, cap
    assert "no publisher of" not in cap.err, cap.err


def test_hz_of_a_topic_nobody_publishes_says_so(bus, capsys):
    """`topic hz /links/A-B/chanel` (a typo) printed 0.00 Hz a window without a word (echo warned)."""
    rc = _with_publisher(lambda: cli_main(["topic", "hz", "/links/A-B/chanel", TOPIC, "--duration", "1.5"]))
    cap = capsys.readouterr()
    assert rc == 0
    assert "hz: no publisher of /links/A-B/chanel yet" in cap.err, cap.err
    assert f"no publisher of {TOPIC}" not in cap.err, cap.err
