"""ScaR inference on ONNX Runtime: a batch of links in, their scatterer densities out.

No torch here: this is what the live ``scar`` node and ``somv2v evaluate`` use. The model
takes the raw feature maps ``float32 [B, C, 80, 80]`` (input "features") and returns the
densities ``float32 [B, 10, 10]`` (output "density"); the batch axis is dynamic. C is 3 (the
paper's layers) plus the extra layers named in the metadata ``feature_layers`` (a JSON list,
``somv2v.scar.features.FEATURE_LAYERS``); ``layers`` tells callers which to compute.

A model trained on counts (metadata ``target: count``) outputs scatterers per label cell;
``predict`` then needs each link's box and divides by its label-cell area, so callers always
get densities. ``run`` returns the network's raw output.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from somv2v.errors import ModelError, SomError
from somv2v.scar.features import check_layers, label_cell_area, layer_versions, n_channels

DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "data" / "scar_default.onnx"
TARGETS = ("density", "count")  # what the network regresses (ONNX metadata "target")
OUT_GRID = 10   # the label's grid: the network predicts [B, 10, 10] (the wire's ScattererMap.density)


def _json_or_text(v: str):
    try:
        return json.loads(v)
    except ValueError:
        return v


class ScarModel:
    def __init__(self, session, path: Path):
        self.session = session
        self.path = path
        inp = session.get_inputs()[0]
        self.input_name = inp.name
        self.output_name = session.get_outputs()[0].name
        self.input_shape = tuple(inp.shape)
        meta = session.get_modelmeta().custom_metadata_map
        self.metadata = {k: _json_or_text(v) for k, v in meta.items()}
        self.grid = int(self.input_shape[-1]) if isinstance(self.input_shape[-1], int) else 80
        self.target = str(self.metadata.get("target", "density"))
        if self.target not in TARGETS:
            raise ModelError(f"{path}: unknown output target {self.target!r} in the model metadata")
        try:
            self.layers = check_layers(self.metadata.get("feature_layers", ()))
        except SomError as e:
            raise ModelError(f"{path}: {e}") from None
        trained = self.metadata.get("layer_versions") or {}
        for name, want in layer_versions(self.layers).items():
            got = trained.get(name, 1) if isinstance(trained, dict) else None
            if got != want:
                raise ModelError(f"{path}: trained on version {got} of the {name!r} layer, this code computes "
                                 f"version {want} (features.LAYER_VERSIONS): retrain it, or run the somv2v it was "
                                 f"trained with")
        self.channels = n_channels(self.layers)

    @classmethod
    def load(cls, path: str | Path | None = None, threads: int | None = None) -> "ScarModel":
        import onnxruntime as ort

        path = Path(path) if path is not None else DEFAULT_MODEL
        if not path.is_file():
            raise ModelError(f"{path}: no such model file" + (
                " (the shipped default is missing: reinstall somv2v)" if path == DEFAULT_MODEL else ""))
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        # No spinning: idle ONNX Runtime workers otherwise burn ~30 ms of CPU after each call,
        # taken on two cores from the processes that work on the same frame.
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
        opts.log_severity_level = 3
        try:
            sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:
            raise ModelError(f"{path}: not a loadable ONNX model ({e})") from None
        model = cls(sess, path)
        shape = model.input_shape
        if len(shape) != 4 or tuple(shape[1:]) != (model.channels, 80, 80):
            raise ModelError(f"{path}: model input shape {list(shape)} does not match the ScaR "
                             f"features [batch, {model.channels}, 80, 80] (layers: paper + {list(model.layers)})")
        # the output too: a model of another output ran, and evaluate ended in a traceback, the node exited (a review)
        out = tuple(sess.get_outputs()[0].shape)
        if len(out) != 3 or any(isinstance(d, int) and d != OUT_GRID for d in out[1:]):
            raise ModelError(f"{path}: model output shape {list(out)} is not the ScaR density grid "
                             f"[batch, {OUT_GRID}, {OUT_GRID}]")
        return model

    def run(self, maps: np.ndarray) -> np.ndarray:
        """The network's raw output for feature maps [B, C, 80, 80] (or one [C, 80, 80])."""
        x = np.ascontiguousarray(maps, dtype=np.float32)
        if x.ndim == 3:
            x = x[None]
        if x.ndim != 4 or x.shape[1:] != (self.channels, 80, 80):
            raise ModelError(f"features of shape {list(x.shape)} do not match the model input "
                             f"[batch, {self.channels}, 80, 80] of {self.path.name}")
        y = self.session.run([self.output_name], {self.input_name: x})[0]
        if y.shape[1:] != (OUT_GRID, OUT_GRID):   # a symbolic output shape is only known now
            raise ModelError(f"{self.path.name}: predicted shape {list(y.shape)}, not [batch, {OUT_GRID}, {OUT_GRID}]")
        return y

    def predict(self, maps: np.ndarray, boxes: np.ndarray | None = None) -> np.ndarray:
        """Scatterer densities (1/m^2) [B, 10, 10]; ``boxes`` [B, 4] is needed by count models."""
        y = self.run(maps)
        if self.target == "density":
            return y
        if boxes is None:
            raise ModelError(f"{self.path.name} predicts scatterers per cell: pass the link boxes to predict()")
        b = np.asarray(boxes, np.float64).reshape(-1, 4)
        if len(b) != len(y):
            raise ModelError(f"{len(b)} boxes for {len(y)} feature maps")
        return (y / label_cell_area(b, y.shape[-1])[:, None, None]).astype(np.float32)

    def predict_batched(self, maps: np.ndarray, boxes: np.ndarray | None = None, batch: int = 256) -> np.ndarray:
        return np.concatenate([self.predict(maps[i:i + batch], None if boxes is None else boxes[i:i + batch])
                               for i in range(0, len(maps), batch)])
