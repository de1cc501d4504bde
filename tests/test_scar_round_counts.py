"""Rounding an exported count model's output to whole scatterers (somv2v/scar/round_counts.py, issue 10)."""
import subprocess
import sys

import numpy as np
import pytest

from somv2v.errors import ModelError


def _count_model(path, target="count", channels=3, head="occ-count"):
    """A tiny ONNX model of the ScaR interface: features [B, C, 80, 80] -> counts [B, 10, 10]
    (twice the first channel's 8 x 8 mean), with the metadata a count model carries."""
    import onnx
    from onnx import TensorProto, helper
    x = helper.make_tensor_value_info("features", TensorProto.FLOAT, ["B", channels, 80, 80])
    y = helper.make_tensor_value_info("density", TensorProto.FLOAT, ["B", 10, 10])
    nodes = [helper.make_node("Slice", ["features", "s0", "s1", "ax"], ["c0"]),
             helper.make_node("AveragePool", ["c0"], ["p"], kernel_shape=[8, 8], strides=[8, 8]),
             helper.make_node("Squeeze", ["p", "ax"], ["q"]),
             helper.make_node("Mul", ["q", "k"], ["density"])]
    inits = [helper.make_tensor("s0", TensorProto.INT64, [1], [0]), helper.make_tensor("s1", TensorProto.INT64, [1], [1]),
             helper.make_tensor("ax", TensorProto.INT64, [1], [1]), helper.make_tensor("k", TensorProto.FLOAT, [], [2.0])]
    m = helper.make_model(helper.make_graph(nodes, "g", [x], [y], inits), opset_imports=[helper.make_opsetid("", 18)])
    for k, v in (("target", target), ("feature_layers", "[]"), ("head", head)):
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(m, str(path))
    return path


def test_the_rounded_model_outputs_the_rint_of_the_counts_and_the_same_non_zero_cells(tmp_path):
    from somv2v.scar.infer import ScarModel
    from somv2v.scar.round_counts import is_rounded, set_round_counts
    src = _count_model(tmp_path / "m.onnx")
    dst = set_round_counts(src, tmp_path / "r.onnx", why="a test")
    a, b = ScarModel.load(src), ScarModel.load(dst)
    x = np.random.default_rng(1).random((5, 3, 80, 80)).astype(np.float32) * 1.8
    x[:, :, :8, :8] = 0.25   # a cell whose count is exactly 0.5: half to even (0), as numpy.rint
    ya, yb = a.run(x), b.run(x)
    assert np.array_equal(yb, np.rint(ya)) and yb[0, 0, 0] == 0.0
    assert len(np.unique(np.round(ya, 3))) > 10 and set(np.unique(yb)) <= {0.0, 1.0, 2.0, 3.0, 4.0}
    assert is_rounded(b.metadata) and not is_rounded(a.metadata) and b.metadata["round_counts"]["why"] == "a test"
    with pytest.raises(ModelError, match="rounded already"):
        set_round_counts(dst, tmp_path / "rr.onnx")
    with pytest.raises(ModelError, match="not scatterers per cell"):
        set_round_counts(_count_model(tmp_path / "d.onnx", target="density"), tmp_path / "dd.onnx")
    with pytest.raises(ModelError, match="rounding would change which cells are non-zero"):
        set_round_counts(_count_model(tmp_path / "relu.onnx", head="relu"), tmp_path / "rr2.onnx")


def test_the_channel_model_places_the_same_scatterers_from_rounded_counts(tmp_path):
    """The channel already placed round(density x cell area): rounding in the model changes its input maps'
    numbers, not the scatterers it places (counts_from_density on both, over many boxes and counts)."""
    from somv2v.channel.scatterers import counts_from_density
    from somv2v.scar.infer import ScarModel
    from somv2v.scar.round_counts import set_round_counts
    src = _count_model(tmp_path / "m.onnx")
    a, b = ScarModel.load(src), ScarModel.load(set_round_counts(src, tmp_path / "r.onnx"))
    rng = np.random.default_rng(2)
    x = (rng.random((64, 3, 80, 80)) * 1.5).astype(np.float32)
    boxes = np.c_[rng.uniform(-50, 0, (64, 2)), rng.uniform(5, 140, (64, 2))]
    boxes[:, 2:] += boxes[:, :2]
    da, db = a.predict(x, boxes), b.predict(x, boxes)
    assert not np.array_equal(da, db)
    for i in range(len(x)):
        assert np.array_equal(counts_from_density(da[i], boxes[i]), counts_from_density(db[i], boxes[i]))


def test_the_shipped_default_gives_the_channel_the_counts_its_raw_output_gave(tmp_path):
    """On the shipped default itself (its rounding stripped for the raw counts): the same non-zero cells and
    the same counts_from_density, link by link, on plausible feature maps of many box sizes."""
    from somv2v.channel.scatterers import counts_from_density
    from somv2v.scar.infer import DEFAULT_MODEL, ScarModel
    from somv2v.scar.round_counts import strip_round_counts
    shipped = ScarModel.load(DEFAULT_MODEL)
    raw = ScarModel.load(strip_round_counts(DEFAULT_MODEL, tmp_path / "raw.onnx"))
    rng = np.random.default_rng(5)
    x = (rng.random((32, shipped.channels, 80, 80)) * np.array([50.0, 8.0, 100.0] + [1.0] * (shipped.channels - 3))
         [None, :, None, None]).astype(np.float32)
    boxes = np.c_[rng.uniform(-50, 0, (32, 2)), rng.uniform(5, 140, (32, 2))]
    boxes[:, 2:] += boxes[:, :2]
    a, b = raw.predict(x, boxes), shipped.predict(x, boxes)
    assert (b > 0).sum() > 20 and np.array_equal(a > 0, b > 0) and not np.array_equal(a, b)
    for i in range(len(x)):
        assert np.array_equal(counts_from_density(a[i], boxes[i]), counts_from_density(b[i], boxes[i]))


def test_the_shipped_count_models_are_rounded():
    from somv2v.scar.evaluate import model_name
    from somv2v.scar.infer import DEFAULT_MODEL, ScarModel
    from somv2v.scar.round_counts import is_rounded
    for path in (DEFAULT_MODEL, DEFAULT_MODEL.parent / "scar_wide.onnx"):
        m = ScarModel.load(path)
        assert m.target == "count" and is_rounded(m.metadata), path.name
        assert "counts rounded" in model_name(m)   # the evaluation's table says so
        y = m.run(np.random.default_rng(3).random((2, m.channels, 80, 80)).astype(np.float32) * 5)
        assert np.array_equal(y, np.rint(y))


def test_export_rounds_an_onnx_model_and_refuses_a_checkpoint_in_one_line(tmp_path):
    src = _count_model(tmp_path / "m.onnx")
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "export", str(src), "--out", str(tmp_path / "r.onnx"),
                        "--round-counts", "--why", "cli"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "counts rounded" in r.stdout, r.stderr
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "export", str(tmp_path / "r.onnx"), "--out",
                        str(tmp_path / "rr.onnx"), "--round-counts"], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "rounded already" in r.stderr and "Traceback" not in r.stderr
    # both flags on a rounded model, --out the input: refused before anything is written
    before = (tmp_path / "r.onnx").read_bytes()
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "export", str(tmp_path / "r.onnx"), "--out",
                        str(tmp_path / "r.onnx"), "--occ-threshold", "0.4", "--round-counts"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode != 0 and "rounded already" in r.stderr and (tmp_path / "r.onnx").read_bytes() == before


def test_stripping_the_rounding_gives_back_the_raw_counts(tmp_path):
    """What the P_reg budget splits (benchmarks/scar_preg_budget.py) is the head's raw output, also for a
    shipped rounded model: strip_round_counts undoes set_round_counts exactly."""
    from somv2v.scar.infer import ScarModel
    from somv2v.scar.round_counts import is_rounded, set_round_counts, strip_round_counts
    src = _count_model(tmp_path / "m.onnx")
    back = strip_round_counts(set_round_counts(src, tmp_path / "r.onnx"), tmp_path / "b.onnx")
    x = np.random.default_rng(4).random((3, 3, 80, 80)).astype(np.float32) * 1.8
    a, b = ScarModel.load(src), ScarModel.load(back)
    assert np.array_equal(a.run(x), b.run(x)) and not is_rounded(b.metadata)
    with pytest.raises(ModelError, match="no rounding"):
        strip_round_counts(src, tmp_path / "x.onnx")
