"""Export a trained ScaR checkpoint to ONNX and check it against PyTorch.

The dynamo exporter (opset 18) handles ``max_unpool2d``, which the legacy exporter rejects.
The batch axis stays dynamic so the live node can run all links of a frame in one call.
The model's configuration and training summary go into the ONNX metadata, where
``ScarModel`` (no torch) can read them; ``feature_layers`` tells it which extra input layers
to compute (``somv2v.scar.features``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from somv2v.errors import ModelError


def export_onnx(model: torch.nn.Module, out: Path, metadata: dict | None = None) -> Path:
    import onnx

    model = model.eval()
    c = model.config.in_channels
    x = torch.rand(2, c, 80, 80) * torch.tensor([50.0, 8.0, 100.0] + [1.0] * (c - 3)).view(1, c, 1, 1)
    # what ScarModel needs to feed and read the network: the layers it must compute, the head
    from somv2v.scar.features import layer_versions
    metadata = {"feature_layers": list(model.config.layers), "layer_versions": layer_versions(model.config.layers),
                "head": model.config.head, **(metadata or {})}
    batch = torch.export.Dim("batch", min=1, max=4096)
    out.parent.mkdir(parents=True, exist_ok=True)
    prog = torch.onnx.export(model, (x,), dynamo=True, opset_version=18, input_names=["features"],
                             output_names=["density"], dynamic_shapes={"x": {0: batch}}, verbose=False)
    prog.save(str(out))
    m = onnx.load(str(out))
    for k, v in (metadata or {}).items():
        p = m.metadata_props.add()
        p.key, p.value = k, v if isinstance(v, str) else json.dumps(v)
    onnx.save(m, str(out))
    return out


def parity(model: torch.nn.Module, onnx_path: Path, x: np.ndarray) -> float:
    """Largest |onnx - torch| relative to max |torch| on the batch ``x``."""
    from somv2v.scar.infer import ScarModel

    model = model.eval()
    with torch.no_grad():
        ref = model(torch.from_numpy(np.asarray(x, np.float32))).numpy()
    got = ScarModel.load(onnx_path).run(x)
    if got.shape != ref.shape:
        raise ModelError(f"ONNX output shape {got.shape} != PyTorch {ref.shape}")
    return float(np.abs(got - ref).max() / max(np.abs(ref).max(), 1e-12))
