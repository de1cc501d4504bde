"""The ScaR model the scar node runs: ``somv2v.scar.infer.ScarModel`` (ONNX Runtime, no torch).

Its sessions never spin: idle ONNX Runtime workers otherwise burn ~30 ms of CPU after each
call, taken on two cores from the channel processes working on the same frame.
"""
from __future__ import annotations

from somv2v.scar.infer import DEFAULT_MODEL as SHIPPED  # noqa: F401  (re-exported for the nodes)
from somv2v.scar.infer import ScarModel


def load_model(path=None, threads: int = 2) -> ScarModel:
    """The model at ``path`` (None: the shipped default); ModelError names the file when it is missing or does not fit."""
    return ScarModel.load(path, threads)
