"""A damaged dataset or a bad build flag stops `somv2v dataset` with one line (left by the twentieth session's
probe: each case was a traceback or a flag silently ignored)."""
import json
import shutil

import numpy as np
import pytest

from somv2v.world.dataset import BuildConfig
from tests.test_bad_input_cli import one_line_error


@pytest.mark.parametrize("argv,needle", [
    (["--split-block", "-5"], "--split-block must be >= 1"),
    (["--split-block", "0"], "--split-block must be >= 1"),
    (["--split-guard", "-1"], "--split-guard must be >= 0"),
    (["--split-block", "10", "--split-guard", "5"], "drops every snapshot of a 10-snapshot block"),
])
def test_bad_split_flags_are_one_line(capsys, tmp_path, argv, needle):
    one_line_error(capsys, ["dataset", "build", "--out", str(tmp_path / "d"), "--snapshots", "1:2", "--quiet", *argv],
                   needle)
    assert not (tmp_path / "d").exists()


def test_split_guard_counts_without_split_block(monkeypatch, tmp_path):
    """--split-guard alone was ignored (the default block's guard of 5 was used)."""
    import somv2v.world.dataset as dataset
    seen = {}

    def fake_build(out, sc, vtds, snaps, cfg, **kw):
        seen["cfg"] = cfg
        return {"samples": 0, "built": 0, "wall_s": 0.0, "bytes": 0}
    monkeypatch.setattr(dataset, "build_dataset", fake_build)
    from runtime.cli import main as cli_main
    assert cli_main(["dataset", "build", "--out", str(tmp_path / "d"), "--snapshots", "1:2", "--quiet",
                     "--split-guard", "2"]) == 0
    assert seen["cfg"].split_guard == 2 and seen["cfg"].split_block == BuildConfig().split_block
    assert cli_main(["dataset", "build", "--out", str(tmp_path / "d"), "--snapshots", "1:2", "--quiet",
                     "--split-block", "20"]) == 0
    assert seen["cfg"].split_guard == 2 and seen["cfg"].split_block == 20   # a tenth of the block, as before


@pytest.fixture
def copy_of(small_dataset, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(small_dataset[0], root)
    return root


@pytest.mark.parametrize("field,value,needle", [
    ("split", "train", "'split' is a str, should be a list"),
    ("links", 18, "'links' is a int, should be a list"),
    ("snapshots", True, "'snapshots' is a bool, should be a int"),
    ("split", [0, 1], "2 split entries for"),
    ("split", None, "'split' is a NoneType"),
])
def test_a_manifest_of_the_wrong_types_is_one_line(capsys, copy_of, field, value, needle):
    p = copy_of / "low" / "manifest.json"
    man = json.loads(p.read_text())
    man[field] = value
    p.write_text(json.dumps(man))
    one_line_error(capsys, ["dataset", "info", "--data", str(copy_of)], str(p), needle)


def test_a_manifest_split_entry_out_of_range_is_one_line(capsys, copy_of):
    p = copy_of / "low" / "manifest.json"
    man = json.loads(p.read_text())
    man["split"][0] = 7
    p.write_text(json.dumps(man))
    one_line_error(capsys, ["dataset", "info", "--data", str(copy_of)], "split entry 7")


def test_a_shard_without_an_array_is_one_line_naming_it(capsys, copy_of):
    shard = sorted((copy_of / "low").glob("snap_*.npz"))[0]
    with np.load(shard) as z:
        arrays = {k: z[k] for k in z.files if k != "n_valid"}
    np.savez(shard, **arrays)
    one_line_error(capsys, ["dataset", "info", "--data", str(copy_of)], str(shard), "no 'n_valid' array")


def test_a_manifest_needs_only_what_every_reader_takes(tmp_path):
    """Review: requiring config, scenario and objects refused the channel tools' datasets, which have none."""
    from somv2v.world.dataset import check_manifest
    check_manifest({"links": ["Car1-Car2"], "split": [0, 1, 2]}, tmp_path / "m.json")
    with pytest.raises(Exception, match="no 'split'"):
        check_manifest({"links": []}, tmp_path / "m.json")


def test_a_missing_vtd_names_the_ones_there_instead_of_a_whole_new_build(capsys, copy_of):
    """A probe of other layouts: `evaluate` on a dataset built for one VTD said "no dataset here ... build one with
    `somv2v dataset build --out DIR`", which starts a full three-VTD build; `dataset show` of a snapshot not
    there did not say which are."""
    err = one_line_error(capsys, ["dataset", "info", "--data", str(copy_of), "--vtd", "high"], "no high VTD",
                         "it has low", "--vtd low")
    assert "dataset build" not in err
    one_line_error(capsys, ["dataset", "show", "--data", str(copy_of), "--vtd", "low", "--snapshot", "999",
                            "--link", "Car1-Car2", "--out", str(copy_of / "x.png")], "snapshot 999", "it has 1, 2")


@pytest.mark.parametrize("snaps", ["", " ", "1,,3"])
def test_an_empty_snapshot_list_is_refused(capsys, monkeypatch, tmp_path, snaps):
    # --snapshots "" meant every one of the 1500 snapshots (a CLI probe, 23rd session)
    import somv2v.world.dataset as dataset

    def fake_build(out, sc, vtds, snaps, cfg, **kw):   # not hours of ray tracing where the refusal is missing
        raise AssertionError(f"built {len(snaps)} snapshots")
    monkeypatch.setattr(dataset, "build_dataset", fake_build)
    one_line_error(capsys, ["dataset", "build", "--out", str(tmp_path / "d"), "--snapshots", snaps, "--quiet"],
                   "--snapshots", "expected N, A:B")
    assert not (tmp_path / "d").exists()


def test_ctrl_c_ends_a_build_in_one_line(tmp_path):
    """Ctrl-C (SIGINT to the process group) printed a KeyboardInterrupt traceback from each build worker (a CLI
    probe, 23rd session); the workers ignore it, the parent stops them and says the build resumes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.conftest import HAVE_SIONNA
    if not HAVE_SIONNA:
        pytest.skip("needs Sionna RT (the `rt` extra)")
    out = tmp_path / "d"
    p = subprocess.Popen([sys.executable, "-m", "runtime.cli", "dataset", "build", "--vtd", "low", "--snapshots",
                          "1:12", "--split-block", "2", "--split-guard", "0", "--workers", "2", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    end = time.monotonic() + 240
    while not list(out.glob("**/snap_*.npz")) and p.poll() is None and time.monotonic() < end:
        time.sleep(0.2)   # a shard written: both workers are running and the parent waits on them
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "interrupted with" in err and "rerun the same command to resume" in err, err
