"""Review (measurement commands): the scar.infer floor takes the shipped model's GMAC per link from the bench table's
row of its variant name (somv2v/data/scar_bench.json "w8-d10-skip": 0.0456, counted on a 3-channel build), but the
shipped model has in_channels 8 (its extra layers): count_macs of its own config is 0.0479 GMAC, so the floor is
5 % under the model's MACs (runtime/bench_floor.py gmac_per_link: the variant's row, not the model's config)."""
import dataclasses

import pytest


def test_infer_floor_uses_the_shipped_models_own_macs():
    pytest.importorskip("torch")
    from nodes.scar_model import load_model
    from runtime.bench_floor import gmac_per_link
    from somv2v.scar.segnet import SegNetConfig, build, count_macs
    cfg = dict(load_model(None, 1).metadata["config"])
    cfg["layers"] = tuple(cfg["layers"])
    names = {f.name for f in dataclasses.fields(SegNetConfig)}
    own = count_macs(build(SegNetConfig(**{k: v for k, v in cfg.items() if k in names}))) / 1e9
    assert gmac_per_link(None) == pytest.approx(own, rel=0.01)
