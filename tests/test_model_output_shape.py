"""Review (offline ML CLI): ScarModel.load checks an ONNX model's input shape but not its output. An ONNX without
somv2v metadata whose output is not [batch, 10, 10] makes `somv2v evaluate` end in a ValueError traceback from
somv2v/scar/metrics.py; `launch --check scar.model:=` accepts it and the live scar node then exits."""
import pytest

onnx = pytest.importorskip("onnx")

from runtime.cli import main as cli_main
from tests.synthetic_datasets import write_single_scene
from tests.test_bad_input_cli import one_line_error


def _identity_model(path):
    from onnx import TensorProto, helper
    x = helper.make_tensor_value_info("features", TensorProto.FLOAT, ["N", 3, 80, 80])
    y = helper.make_tensor_value_info("density", TensorProto.FLOAT, ["N", 3, 80, 80])
    g = helper.make_graph([helper.make_node("Identity", ["features"], ["density"])], "g", [x], [y])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])
    m.ir_version = 9
    onnx.save(m, str(path))
    return path


def test_evaluate_a_model_with_the_wrong_output_is_one_line(capsys, tmp_path):
    root = write_single_scene(tmp_path / "ds")
    model = _identity_model(tmp_path / "plain.onnx")
    try:
        one_line_error(capsys, ["evaluate", "--model", str(model), "--data", str(root), "--vtd", "low"], "plain.onnx")
    except ValueError as e:
        pytest.fail(f"traceback: ValueError: {e}")


def test_the_model_loader_refuses_an_output_that_is_not_the_label_grid(tmp_path):
    from somv2v.errors import ModelError
    from somv2v.scar.infer import ScarModel
    with pytest.raises(ModelError):
        ScarModel.load(_identity_model(tmp_path / "plain.onnx"))
