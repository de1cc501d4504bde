"""Output paths and numbers are checked before the work, not after it (left by the twentieth session's probe:
`train --export DIR` failed after the training, `bench --json DIR` after every benchmark, `evaluate --threads
-1` and `bench --scar-workers 99` were taken, `export --data` of a missing dataset fell back to random inputs)."""
import pytest

from runtime.cli import main as cli_main
from tests.test_bad_input_cli import one_line_error


def _never(*a, **k):
    raise AssertionError("the work started before its output path was checked")


@pytest.mark.parametrize("make", ["dir", "under_file"])
def test_bench_json_is_checked_before_the_benchmark(capsys, monkeypatch, tmp_path, make):
    import runtime.bench
    monkeypatch.setattr(runtime.bench, "run_bench", _never)
    target = tmp_path / "adir"
    target.mkdir()
    if make == "under_file":
        (tmp_path / "f").write_text("x")
        target = tmp_path / "f" / "r.json"
    one_line_error(capsys, ["bench", "--links", "1", "--json", str(target)], "--json",
                   "is a directory" if make == "dir" else "is a file, not a folder")


@pytest.mark.parametrize("argv,needle", [
    (["--links", "18", "--scar-workers", "99"], "--scar-workers 99: more than the 9 link pairs"),
    (["--links", "1", "6", "--channel-workers", "7"], "--channel-workers 7: more than the 6 links"),
])
def test_bench_refuses_more_workers_than_it_can_use(capsys, monkeypatch, argv, needle):
    import runtime.bench
    monkeypatch.setattr(runtime.bench, "run_bench", _never)
    one_line_error(capsys, ["bench", *argv], needle)


def test_train_export_is_checked_before_the_training(capsys, tmp_path):
    pytest.importorskip("torch")
    (tmp_path / "m.onnx").mkdir()
    one_line_error(capsys, ["train", "--data", str(tmp_path / "nodata"), "--out", str(tmp_path / "run"), "--export",
                            str(tmp_path / "m.onnx")], "--export", "is a directory")
    assert not (tmp_path / "run").exists()


def test_evaluate_checks_threads_and_json_before_it_runs(capsys, monkeypatch, tmp_path):
    import somv2v.scar.evaluate
    monkeypatch.setattr(somv2v.scar.evaluate, "evaluate", _never)
    one_line_error(capsys, ["evaluate", "--data", str(tmp_path), "--threads", "-1"], "--threads -1")
    one_line_error(capsys, ["evaluate", "--data", str(tmp_path), "--json", str(tmp_path)], "--json", "is a directory")
    (tmp_path / "f").write_text("x")
    one_line_error(capsys, ["evaluate", "--data", str(tmp_path), "--figures", str(tmp_path / "f")], "--figures",
                   "is a file")


def test_export_of_a_missing_dataset_is_one_line_and_writes_nothing(capsys, tmp_path):
    pytest.importorskip("torch")
    ck = tmp_path / "best.pt"
    ck.write_bytes(b"not read: the dataset is checked first")
    one_line_error(capsys, ["export", str(ck), "--out", str(tmp_path / "m.onnx"), "--data", str(tmp_path / "none")],
                   "no dataset here")
    assert not (tmp_path / "m.onnx").exists()


def test_bag_outputs_under_a_file_are_refused_in_one_line_before_the_work(capsys, tmp_path):
    """Every bag command's output follows the one rule of somv2v.outputs (bag import and export had only a
    'not a regular file' check of their own: a folder part that is a file, or an unwritable folder, came out of
    the writer after the reading)."""
    from tests.io_fixtures import simulated, write_rosbag
    (tmp_path / "f").write_text("x")
    out = str(tmp_path / "f" / "o.mcap")
    src = tmp_path / "ros2"
    write_rosbag(src, simulated(frames=2))
    one_line_error(capsys, ["bag", "import", str(src), "--map", "/Car1/points=Car1", "--odom", "/Car1/odom=Car1", "-o", out],
                   "-o", "is a file, not a folder")
    bag = tmp_path / "b.mcap"
    assert cli_main(["bag", "sim", str(bag), "--seconds", "0.3"]) == 0
    capsys.readouterr()
    one_line_error(capsys, ["bag", "export", str(bag), "--foxglove", out], "--foxglove", "is a file, not a folder")
    one_line_error(capsys, ["bag", "sim", out, "--seconds", "0.3"], "is a file, not a folder")
