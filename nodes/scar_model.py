"""The ScaR model the scar node runs: somv2v.scar.infer.ScarModel when it is installed,
else a minimal ONNX Runtime loader with the same interface (load(path), predict(maps)).

The fallback keeps the node usable while the ScaR package is being written; both raise
somv2v.errors.ModelError with the path when the model is missing or does not fit.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from somv2v.errors import ModelError

SHIPPED = Path(__file__).resolve().parent.parent / "somv2v" / "data" / "scar_default.onnx"


class OnnxScarModel:
    def __init__(self, session, path):
        self.session, self.path = session, path
        self.input_name = session.get_inputs()[0].name

    @classmethod
    def load(cls, path=None, threads: int = 0):
        import onnxruntime as ort
        p = Path(path) if path else SHIPPED
        if not p.is_file():
            raise ModelError(f"ScaR model {p}: no such file (export one with `somv2v export`, or pass model:=PATH)")
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
        try:
            sess = ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:
            raise ModelError(f"ScaR model {p}: ONNX Runtime cannot load it ({exc})") from None
        shape = sess.get_inputs()[0].shape
        if len(shape) != 4 or shape[1] not in (3, "3"):
            raise ModelError(f"ScaR model {p}: input shape {shape}, expected [B, 3, 80, 80]")
        return cls(sess, p)

    def predict(self, maps: np.ndarray) -> np.ndarray:
        maps = np.ascontiguousarray(maps, dtype=np.float32)
        out = self.session.run(None, {self.input_name: maps})[0]
        return out.reshape(out.shape[0], out.shape[-2], out.shape[-1]).astype(np.float32, copy=False)


def load_model(path=None, threads: int = 2):
    """The ScaR model for the live node: somv2v.scar.infer.ScarModel (no ONNX Runtime thread spinning:
    idle workers otherwise burn ~30 ms CPU per call, taken from the channel processes on two cores)."""
    try:
        from somv2v.scar.infer import ScarModel
    except ImportError:
        return OnnxScarModel.load(path, threads)
    return ScarModel.load(path, threads)


def write_tiny_model(path) -> Path:
    """A small stand-in SegNet (8x8 average pool, 1x1 conv, ReLU): [B,3,80,80] -> [B,10,10], with a realistic
    number of scatterers per link (the channel model's cost grows with it).

    For tests and the transport benchmark when no trained model is shipped. Needs `onnx`."""
    import onnx
    from onnx import TensorProto, helper
    # scaled so that a link gets ~30 scatterers (the median of the ray-traced labels of the crossroad dataset)
    w = np.array([2.2e-4, 0.011, 0.0], np.float32).reshape(1, 3, 1, 1)
    b = np.zeros(1, np.float32)
    nodes = [
        helper.make_node("AveragePool", ["maps"], ["pooled"], kernel_shape=[8, 8], strides=[8, 8]),
        helper.make_node("Conv", ["pooled", "w", "b"], ["conv"]),
        helper.make_node("Relu", ["conv"], ["relu"]),
        helper.make_node("Squeeze", ["relu", "axis"], ["density"]),
    ]
    inits = [helper.make_tensor("w", TensorProto.FLOAT, w.shape, w.ravel()),
             helper.make_tensor("b", TensorProto.FLOAT, b.shape, b),
             helper.make_tensor("axis", TensorProto.INT64, [1], [1])]
    graph = helper.make_graph(nodes, "tiny_scar",
                              [helper.make_tensor_value_info("maps", TensorProto.FLOAT, ["B", 3, 80, 80])],
                              [helper.make_tensor_value_info("density", TensorProto.FLOAT, ["B", 10, 10])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(p))
    return p
