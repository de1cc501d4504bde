"""Round an exported count model's output to whole scatterers (no torch: the ONNX graph itself).

Why (issue 10): a count model's head regresses the Poisson mean of a cell's scatterers (1.4-1.5 where the
label holds 1, 1.8 where it holds 2: ``benchmarks/scar_preg_budget.py``), while the label holds whole
scatterers and P_reg sums absolute errors, which the median (the rounded count) keeps smaller than the
mean. On held-out validation scenes the rounded counts score 1.9-3.6 points more P_reg in every recipe
and VTD (``p_reg_round`` in every ``*_budget_val.json``). The channel model already places
round(density x cell area) scatterers (``somv2v.channel.scatterers.counts_from_density``), so what it
receives does not change: the density map the scar node publishes now says what the channel uses.

One ``Round`` node (round half to even, as ``numpy.rint``) is appended to the graph's output; every
weight, the occupancy cut, and so which cells are non-zero, stay as they were: an ``occ-count`` head
outputs 1 + softplus (>= 1) on the cells over its cut, which round to >= 1. Other heads are refused (a
ReLU count below 0.5 would round to 0).
"""
from __future__ import annotations

import json
from pathlib import Path

from somv2v.errors import ModelError
from somv2v.scar.recut import load_onnx

META_KEY = "round_counts"


def is_rounded(metadata: dict) -> bool:
    """True when the model's metadata (a ScarModel's parsed map, or ONNX's raw strings) says its counts
    are rounded."""
    v = metadata.get(META_KEY)
    if isinstance(v, str):
        try:
            v = json.loads(v)
        except ValueError:
            return False
    return bool(v.get("rounded")) if isinstance(v, dict) else False


def check_roundable(src: Path):
    """Refuse, in one line and before anything is written, a model that set_round_counts cannot round;
    returns its ModelProto."""
    m = load_onnx(src)
    meta = {p.key: p.value for p in m.metadata_props}
    if meta.get("target") != "count":
        raise ModelError(f"{src}: predicts {meta.get('target', 'density')}, not scatterers per cell: nothing to round")
    if meta.get("head") != "occ-count":
        # a ReLU count head's counts below 0.5 would round to 0: its non-zero cells (the paper's xi > 0 rule)
        # would change, which this rounding promises not to do
        raise ModelError(f"{src}: has the {meta.get('head', 'relu')} head, not occ-count: rounding would change "
                         f"which cells are non-zero")
    if is_rounded(meta) or any(n.op_type == "Round" and n.name == "round_counts" for n in m.graph.node):
        raise ModelError(f"{src}: its counts are rounded already")
    return m


def set_round_counts(src: Path, dst: Path, why: str = "") -> Path:
    """Write ``src`` (an exported count model) with its output rounded to whole counts to ``dst``."""
    import onnx
    from onnx import helper
    m = check_roundable(src)
    if len(m.graph.output) != 1:
        raise ModelError(f"{src}: expected one graph output, found {len(m.graph.output)}")
    out = m.graph.output[0].name
    raw = out + "_unrounded"
    producers = [n for n in m.graph.node if out in n.output]
    if len(producers) != 1:
        raise ModelError(f"{src}: expected one node making {out!r}, found {len(producers)}")
    node = producers[0]
    node.output[list(node.output).index(out)] = raw
    for n in m.graph.node:   # any other reader of the output reads the unrounded tensor, as before
        for i, x in enumerate(n.input):
            if x == out:
                n.input[i] = raw
    m.graph.node.append(helper.make_node("Round", [raw], [out], name="round_counts"))
    p = m.metadata_props.add()
    p.key, p.value = META_KEY, json.dumps({"rounded": True, "why": why})
    try:
        onnx.checker.check_model(m)
    except Exception as e:  # noqa: BLE001
        raise ModelError(f"{src}: the rounded graph does not check ({e})") from None
    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    onnx.save(m, str(dst))
    return Path(dst)


def strip_round_counts(src: Path, dst: Path) -> Path:
    """``src`` without its rounding (the head's raw counts, as before ``set_round_counts``), to ``dst``: what
    the P_reg budget splits into missed cells and counts (benchmarks/scar_preg_budget.py)."""
    import onnx
    m = load_onnx(src)
    nodes = [n for n in m.graph.node if n.op_type == "Round" and n.name == "round_counts"]
    if len(nodes) != 1:
        raise ModelError(f"{src}: no rounding of its counts to strip")
    node = nodes[0]
    raw, out = node.input[0], node.output[0]
    m.graph.node.remove(node)
    for n in m.graph.node:
        n.output[:] = [out if x == raw else x for x in n.output]
        n.input[:] = [out if x == raw else x for x in n.input]
    keep = [p for p in m.metadata_props if p.key != META_KEY]
    del m.metadata_props[:]
    m.metadata_props.extend(keep)
    onnx.checker.check_model(m)
    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    onnx.save(m, str(dst))
    return Path(dst)
