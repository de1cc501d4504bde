"""`somv2v launch --check` runs every node's own parameter checks without starting it (runtime.params.CHECK_ENV).
Before, it only read the launch file: a bad `lidar_sim.rate_hz:=abc` passed the check and then stopped the real
launch (a probe, twentieth session)."""
from pathlib import Path

import pytest

from runtime.cli import main as cli_main
from tests.test_bad_input_cli import one_line_error

ROOT = Path(__file__).resolve().parent.parent
CROSSROAD = str(ROOT / "launch/crossroad.yaml")


@pytest.mark.parametrize("override,needles", [
    ("lidar_sim.rate_hz:=abc", ("lidar_sim:", "'rate_hz'", "should be float")),
    ("scar.model:=/nonexistent/m.onnx", ("scar:", "no such model file")),
    ("monitor.period_s:=0", ("monitor:", "period_s")),
    ("lidar_sim.first_snapshot:=99999", ("lidar_sim:", "snapshot 99999 is outside")),
    ("scar.align:=sideways", ("scar", "align 'sideways'", "streets, off or a yaw")),
    ("scar.align:=1000", ("scar", "align 1000", "within +-360")),
])
def test_a_bad_node_parameter_fails_the_check_in_one_line(capsys, override, needles):
    one_line_error(capsys, ["launch", "--check", CROSSROAD, override], *needles)


def test_every_node_that_refuses_is_named_once_on_the_one_line(capsys):
    err = one_line_error(capsys, ["launch", "--check", CROSSROAD, "channel.gather_ms:=0.5"], "gather_ms 0.5")
    # both channel workers, each named once (the runner no longer adds the node type in front of the name)
    assert "channel_0: gather_ms" in err and "channel_1: gather_ms" in err and "channel: channel_" not in err, err


def test_a_good_launch_passes_the_check_and_starts_nothing(capsys, tmp_path):
    bag = tmp_path / "rec.mcap"
    p = tmp_path / "l.yaml"
    p.write_text(f"nodes:\n  - node: recorder\n    params: {{output: {bag}, topics: [/Car1/lidar]}}\n"
                 "  - node: synthetic_lidar\n    params: {rate_hz: 10}\n")
    assert cli_main(["launch", "--check", str(p)]) == 0
    out = capsys.readouterr().out
    assert "recorder: recorder" in out and "synthetic_lidar: synthetic_lidar" in out, out
    # the recorder stops before it opens its bag; synthetic_lidar, which has no params_checked() call of its
    # own, stops when it creates its Node (the check would otherwise run it forever)
    assert list(tmp_path.iterdir()) == [p]


def test_a_recorders_bad_compression_is_caught_before_it_opens_a_file(capsys, tmp_path):
    p = tmp_path / "l.yaml"
    p.write_text(f"nodes:\n  - node: recorder\n    params: {{output: {tmp_path / 'r.mcap'}, compression: zip}}\n")
    one_line_error(capsys, ["launch", "--check", str(p)], "recorder:", "compression 'zip'")
    assert list(tmp_path.iterdir()) == [p]


def test_a_check_writes_no_profile(capsys, tmp_path, monkeypatch):
    """Review: with SOMV2V_PROFILE set, each check run wrote (and replaced) <node>.prof."""
    prof = tmp_path / "prof"
    monkeypatch.setenv("SOMV2V_PROFILE", str(prof))
    p = tmp_path / "l.yaml"
    p.write_text("nodes:\n  - node: synthetic_lidar\n    params: {rate_hz: 10, wait_subscribers: true}\n")
    assert cli_main(["launch", "--check", str(p)]) == 0
    assert not prof.exists()
    p.write_text("nodes:\n  - node: synthetic_lidar\n    params: {wait_subscribers: 3}\n")
    one_line_error(capsys, ["launch", "--check", str(p)], "wait_subscribers")   # read before its Node now


def test_overrides_after_check_are_taken(capsys):
    """A README probe: `somv2v launch crossroad --check lidar_sim.rate_hz:=5` (the README's own line) was
    "unrecognized arguments": argparse had taken the empty overrides before it met --check."""
    assert cli_main(["launch", "crossroad", "--check", "lidar_sim.rate_hz:=5"]) == 0
    assert "rate_hz:=5" in capsys.readouterr().out
    one_line_error(capsys, ["launch", "crossroad", "--check", "lidar_sim.rate_hz:=abc"], "should be float")


def test_train_help_names_every_variant(capsys):
    """A README probe: the help listed five variants; the shipped model is w8-d10-skip."""
    pytest.importorskip("torch")
    from somv2v.scar.segnet import VARIANTS
    with pytest.raises(SystemExit):
        cli_main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(v in text for v in VARIANTS), text
