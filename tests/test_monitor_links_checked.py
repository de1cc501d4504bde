"""Review (launch area): the monitor node takes any string or unknown link names as its links.

`links: bogus` (or `monitor.links:=Car1-Car2`, a ROS user's single link without brackets) is iterated
character by character: the monitor prints rows `b`, `o`, `g`, `u`, `s` (or `C`, `a`, `r`, `1`, `-`, `2`)
that never get data, and `somv2v launch --check` passes. channel, scar and foxglove refuse the same value
in one line (nodes/scar.py select_links: "bogus" was taken as five links, twentieth session); the monitor was
left out. Unknown link names (`links:=[Car9-Car1]`) are likewise taken by `somv2v run monitor`.
"""
import pytest

from runtime.cli import main as cli_main
from runtime.params import CHECK_ENV, ParamsChecked
from somv2v.errors import SomError


@pytest.mark.parametrize("links", ["bogus", "Car1-Car2", ["Car9-Car1"]])
def test_monitor_refuses_links_that_are_not_the_scenarios(monkeypatch, links):
    from nodes import monitor
    monkeypatch.setenv(CHECK_ENV, "1")
    try:
        monitor.main({"links": links, "nice": 0, "period_s": 1.0}, {}, "monitor", lambda: True)
    except ParamsChecked:
        pytest.fail(f"monitor accepted links {links!r} (it would show one row per character / a link no one sends)")
    except SomError as exc:
        assert "links" in str(exc)


def test_launch_check_refuses_a_monitor_link_string_in_one_line(capsys, tmp_path):
    p = tmp_path / "l.yaml"
    p.write_text("links: all\nnodes:\n  - node: monitor\n    params: {period_s: 2.0, nice: 0}\n")
    rc = cli_main(["launch", "--check", str(p), "monitor.links:=Car1-Car2"])
    cap = capsys.readouterr()
    assert rc == 2, f"`launch --check monitor.links:=Car1-Car2` passed (rc {rc}):\n{cap.out}"
    err = cap.err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1 and "links" in err, err
