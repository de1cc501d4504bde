"""A CLI probe and a restart probe (23rd session): each case below was a traceback, a hang, a silent acceptance or
a silently wrong result before."""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from runtime import master
from runtime.cli import main as cli_main
from runtime.graph import free_port
from runtime.launch_file import parse_launch, resolve
from tests.test_bad_input_cli import one_line_error

ROOT = Path(__file__).resolve().parent.parent
CROSSROAD = str(ROOT / "launch/crossroad.yaml")


def test_a_check_of_a_launch_with_a_master_node_starts_no_master(capsys, tmp_path, monkeypatch):
    """It started a real master (listening, answering `node list`), which the check then waited on for 120 s."""
    uri = f"tcp://127.0.0.1:{free_port()}"
    monkeypatch.setenv("SOMV2V_MASTER_URI", uri)
    f = tmp_path / "m.yaml"
    f.write_text("nodes:\n  - node: master\n")
    t0 = time.monotonic()
    assert cli_main(["launch", "--check", str(f)]) == 0
    assert time.monotonic() - t0 < 60 and not master.is_running(uri, 300)
    one_line_error(capsys, ["launch", "--check", str(f), "master.uri:=5"], "master", "expected tcp://HOST:PORT")


@pytest.mark.parametrize("override,needles", [
    ("lidar_sim.seed:=-1", ("'seed' = -1 should be >= 0",)),            # passed, then numpy's traceback
    ("lidar_sim.frames:=-5", ("'frames' = -5 should be >= 0",)),        # taken as "to the end"
    ("lidar_sim.rate_hz:=1e12", ("'rate_hz' = 1000000000000.0 should be >= 0 and <= 1000",)),  # "'1e12' should be float"
    ("lidar_sim.rate_hz:=nan", ("'rate_hz' is NaN",)),
])
def test_lidar_sim_numbers_are_checked_as_numbers(capsys, override, needles):
    one_line_error(capsys, ["launch", "--check", CROSSROAD, override], "lidar_sim:", *needles)


@pytest.mark.parametrize("env,value,needle", [
    ("SOMV2V_LOG_LEVEL", "LOUD", "expected DEBUG, INFO"),
    ("SOMV2V_ADVERTISE_HOST", "bad host", "expected this host's name or address"),
])
def test_environment_settings_a_node_cannot_use_stop_it_in_one_line(env, value, needle):
    r = subprocess.run([sys.executable, "-m", "runtime.runner", "synthetic_lidar", "vehicles:=[Car1]"], cwd=ROOT,
                       env=dict(os.environ, **{env: value}, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_key_given_twice_is_refused_in_a_launch_file_and_a_scenario(capsys, tmp_path):
    """PyYAML keeps the last: `links: all` then `links: [Car1-Car2]` ran two links without a word."""
    f = tmp_path / "dup.yaml"
    f.write_text("links: all\nlinks: [Car1-Car2]\nnodes:\n  - node: monitor\n")
    one_line_error(capsys, ["launch", "--check", str(f)], "key 'links' is given twice (first at line 1)", "line 2")
    f.write_text("x_d: &d {period_s: 1}\nnodes:\n  - node: monitor\n    params: {<<: *d, period_s: 5}\n")
    assert resolve(parse_launch(f.read_text()), []).nodes[0].params["period_s"] == 5   # a merge may be overridden
    sc = tmp_path / "s.yaml"
    text = (ROOT / "somv2v/data/crossroad.yaml").read_text()
    sc.write_text(text + "\nname: again\n" if "\nname:" in text else "name: a\nname: b\n" + text)
    one_line_error(capsys, ["scenario", "validate", str(sc)], "is given twice")


def test_a_reused_anchor_in_a_parameter_is_refused_at_once(capsys, tmp_path):
    """A "billion laughs" list as a node's links: the error line's repr of 387M elements ran for minutes."""
    rows = ['x_a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, cur in zip("abcdefgh", "bcdefghi"):
        rows.append(f"x_{cur}: &{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    f = tmp_path / "laughs.yaml"
    f.write_text("\n".join(rows) + "\nnodes:\n  - node: monitor\n    params: {links: *i}\n")
    t0 = time.monotonic()
    err = one_line_error(capsys, ["launch", "--check", str(f)], "should be all or a non-empty list")
    assert time.monotonic() - t0 < 20 and len(err) < 1000, len(err)


def test_lidar_sim_simulates_the_vehicles_of_the_graphs_links():
    """`vehicles: links` meant the scenario's 18 links: a launch of 4 links among 3 vehicles simulated six."""
    spec = resolve(parse_launch("links: [Car1-Car2, Car2-Car1, Car1-Car3, Car3-Car1]\nnodes:\n"
                                "  - node: lidar_sim\n  - node: scar\n"), [])
    assert spec.nodes[0].params["vehicles"] == ["Car1", "Car2", "Car3"]
    spec = resolve(parse_launch("links: all\nnodes:\n  - node: lidar_sim\n    params: {vehicles: all}\n"), [])
    assert spec.nodes[0].params["vehicles"] == "all"          # as given


def test_an_output_that_is_an_input_is_refused(capsys, tmp_path):
    """`export --out` of the checkpoint it read, `evaluate --json` / `channel fit --out` of a dataset's manifest:
    each replaced its input, with rc 0."""
    from somv2v.errors import SomError
    from somv2v.outputs import refuse_input
    ck = tmp_path / "best.pt"
    ck.write_bytes(b"x")
    with pytest.raises(SomError, match="is the input"):
        refuse_input(ck, "--out", ck)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "manifest.json").write_text("{}")
    with pytest.raises(SomError, match="is a file of the input folder"):
        refuse_input(tmp_path / "data" / "manifest.json", "--json", tmp_path / "data")
    refuse_input(tmp_path / "data" / "new.json", "--json", tmp_path / "data")     # a new file there: allowed
    refuse_input(tmp_path / "eval.json", "--json", tmp_path / "data", None)
    one_line_error(capsys, ["channel", "fit", "--data", str(tmp_path / "data"), "--out",
                            str(tmp_path / "data" / "manifest.json"), "--no-figures"], "is a file of the input folder")
    assert (tmp_path / "data" / "manifest.json").read_text() == "{}"
    one_line_error(capsys, ["evaluate", "--data", str(tmp_path / "data"), "--json",
                            str(tmp_path / "data" / "manifest.json")], "--json", "is a file of the input folder")
    assert (tmp_path / "data" / "manifest.json").read_text() == "{}"
    pytest.importorskip("torch")
    one_line_error(capsys, ["export", str(ck), "--out", str(ck)], "--out", "is the input")
    assert ck.read_bytes() == b"x"


def test_an_interrupted_bag_sim_leaves_no_bag_that_looks_complete(tmp_path):
    """Ctrl-C left a valid bag of the first 24 of 1000 snapshots under the name asked for."""
    import signal
    out = tmp_path / "int.mcap"
    p = subprocess.Popen([sys.executable, "-m", "runtime.cli", "bag", "sim", str(out), "--seconds", "100"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    end = time.monotonic() + 120
    while not any(tmp_path.glob(".int.mcap.*")):          # writing has begun
        assert p.poll() is None and time.monotonic() < end
        time.sleep(0.05)
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    text, _ = p.communicate(timeout=60)
    assert not out.exists() and not list(tmp_path.iterdir()), list(tmp_path.iterdir())
    assert p.returncode == 130 and "interrupted;" in text and "not written" in text and "Traceback" not in text
