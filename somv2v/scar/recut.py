"""Set the occupancy cut of an exported ``occ-count`` ScaR model (no torch: the ONNX graph itself).

Why: the ``occ-count`` head's cut (a cell is non-zero when sigmoid(logit) >= cut) is not learnt,
so it may be chosen on validation data after training, e.g. the cut that keeps the held-out
validation scenes' false alarms at 1 % (``benchmarks/scar_roc.py`` prints it). The checkpoint is
not needed: the exported graph holds the cut as the scalar that its one ``GreaterOrEqual`` after
the ``Sigmoid`` compares with. That scalar and the ``config`` metadata are rewritten; every
weight stays as it was, so the model's per-cell scores (and its recall at a fixed false-alarm
rate) do not change, only which cells it calls non-zero.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from somv2v.errors import ModelError


def check_cut(cut: float) -> float:
    """An occupancy cut, refused in one line unless it lies in (0, 1) (a probability's open range)."""
    if not 0 < cut < 1:
        raise ModelError(f"--occ-threshold {cut}: should be in (0, 1)")
    return cut


def load_onnx(src: Path):
    """The ONNX ModelProto of ``src``, or a one-line ModelError for a file that is not one."""
    import onnx
    try:
        return onnx.load(str(src))
    except Exception as e:  # noqa: BLE001 - any unreadable file is the user's input, not our bug
        raise ModelError(f"{src}: not an ONNX model ({type(e).__name__})") from None


def set_occ_threshold(src: Path, dst: Path, cut: float, why: str = "") -> Path:
    """Write ``src`` with occupancy cut ``cut`` to ``dst``; ``why`` goes into the metadata."""
    import onnx
    from onnx import numpy_helper
    check_cut(cut)
    m = load_onnx(src)
    meta = {p.key: p.value for p in m.metadata_props}
    if meta.get("head") != "occ-count":
        raise ModelError(f"{src}: has the {meta.get('head', 'relu')} head, not occ-count: no cut to set")
    sig = {o for n in m.graph.node if n.op_type == "Sigmoid" for o in n.output}
    inits = {i.name: i for i in m.graph.initializer}
    hits = [n for n in m.graph.node if n.op_type == "GreaterOrEqual" and n.input[0] in sig
            and n.input[1] in inits and numpy_helper.to_array(inits[n.input[1]]).size == 1]
    if len(hits) != 1:
        raise ModelError(f"{src}: expected one sigmoid >= cut in the graph, found {len(hits)}")
    old = inits[hits[0].input[1]]
    arr = numpy_helper.to_array(old)
    old.CopyFrom(numpy_helper.from_array(np.array(cut, arr.dtype).reshape(arr.shape), old.name))
    cfg = json.loads(meta.get("config", "{}"))
    was = cfg.get("occ_threshold")
    if was is not None and abs(float(was) - float(arr)) > 1e-6:
        raise ModelError(f"{src}: the graph's cut {float(arr)} is not its metadata's {was}")
    cfg["occ_threshold"] = float(cut)
    for p in m.metadata_props:
        if p.key == "config":
            p.value = json.dumps(cfg)
    note = {"from": float(arr), "to": float(cut), "why": why}
    found = [p for p in m.metadata_props if p.key == "occ_threshold_set"]
    p = found[0] if found else m.metadata_props.add()
    p.key, p.value = "occ_threshold_set", json.dumps(note)
    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    onnx.save(m, str(dst))
    return Path(dst)
