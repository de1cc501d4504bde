"""The ablation's ranking tools (issue 10): recall at a fixed false-alarm rate, and the table
regenerated from evaluation JSONs."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from tests.benchmark_scripts import load_benchmark

ROOT = Path(__file__).resolve().parents[1]


def test_recall_at_fa_keeps_the_false_alarms_under_the_ceiling():
    roc = load_benchmark("scar_roc")
    rng = np.random.default_rng(0)
    pos = rng.random(20_000) < 0.05
    score = rng.normal(0, 1, pos.size) + 2.0 * pos  # positives score higher on average
    r = roc.recall_at_fa(score, pos, [0.01, 0.1])
    for fa, v in r.items():
        assert v["false_alarm"] <= float(fa) + 1e-12
        # the cut is the tightest allowed: one more negative above it would break the ceiling
        assert (score[~pos] >= v["cut"]).mean() > float(fa) - 1.0 / (~pos).sum()
    assert r["0.01"]["recall"] < r["0.1"]["recall"]
    # ties at 0 (a ReLU head's dead cells) never count as detections
    z = np.zeros(1000)
    z[:10] = 1.0
    p = np.zeros(1000, bool)
    p[:5] = p[500:505] = True
    out = roc.recall_at_fa(z, p, [0.5])["0.5"]
    assert out["recall"] == 0.5 and out["false_alarm"] == 5 / 990
    assert abs(roc.auc(score, pos) - 0.92) < 0.02  # Phi(2 / sqrt 2) = 0.921


def _eval_json(p_reg, fa):
    m = {"p_reg": p_reg, "recall": 0.5, "false_alarm": fa, "p_cla": 0.96, "samples": 10}
    z = {"p_reg": 0.0, "recall": 0.0, "false_alarm": 0.0, "p_cla": 0.95, "samples": 10}
    block = {"model": m, "all-zero": z, "subsets": {"moving": {"model": m, "all-zero": z}}}
    return {"vtd": {v: {**block, "layouts": {"held-out": block, "seen": block}} for v in ("high", "medium", "low")}}


def test_the_table_is_regenerated_from_the_jsons(tmp_path):
    d = tmp_path / "abl"
    d.mkdir()
    for name, p in (("r0-ref", 0.30), ("r0-seed1", 0.31), ("r2-layers", 0.35)):
        for split in ("val", "test"):
            (d / f"{name}_{split}.json").write_text(json.dumps(_eval_json(p, 0.02)))
        (d / f"{name}_row.json").write_text("{}")
    (d / "budget.json").write_text(json.dumps({"epochs": 3, "stride": 1, "base": "--x", "data": "D"}))
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "scar_ablation_table.py"), "--dir", str(d),
                        "--png", str(tmp_path / "a.png")], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    md = (d / "ablation.md").read_text()
    assert "| r2-layers |" in md and "+5.0" in md and "spread of the reference (r0-ref vs r0-seed1): 1.0 points" in md
    assert "+1.0 (within seed spread)" in md  # r0-seed1 itself sits at the spread
    assert (tmp_path / "a.png").stat().st_size > 0


def test_p_reg_budget_splits_the_loss_into_missed_cells_and_count_errors():
    """benchmarks/scar_preg_budget.py: P_reg = 1 - lost_missed - lost_count, each share computed by hand."""
    from somv2v.scar.metrics import scar_metrics
    b = load_benchmark("scar_preg_budget")
    area = np.array([1.0, 4.0])  # label cell areas of two links
    label = np.zeros((2, 10, 10))
    label[0, 0, 0] = 2.0  # 2 scatterers in 1 m^2: found, predicted 3
    label[0, 1, 1] = 1.0  # 1 in 1 m^2: missed
    label[1, 2, 2] = 4 / 4.0  # 4 in 4 m^2: found, predicted exactly
    raw = np.ones((2, 10, 10))
    raw[0, 0, 0], raw[0, 1, 1], raw[1, 2, 2] = 3.0, 1.4, 4.0
    pred = np.zeros_like(label)
    pred[0, 0, 0], pred[1, 2, 2] = 3.0, 1.0
    r = b.budget(pred, raw, label, area)
    total = 2.0 + 1.0 + 1.0
    assert abs(r["lost_missed"] - 1.0 / total) < 1e-12 and abs(r["lost_count"] - 1.0 / total) < 1e-12
    boxes = np.array([[0, 0, 10, 10], [0, 0, 20, 20]], float)  # the same cell areas, for the metric itself
    assert abs(r["p_reg"] - scar_metrics(pred, label, boxes)["p_reg"]) < 1e-12
    assert abs(r["p_reg"] - (1 - r["lost_missed"] - r["lost_count"])) < 1e-12
    assert r["recall"] == 2 / 3 and abs(r["recall_density"] - 3 / total) < 1e-12
    assert abs(r["p_reg_all_found"] - (1 - (1.0 + 0.4) / total)) < 1e-12  # every cell at its uncut count
    assert abs(r["p_reg_count1"] - (1 - (1.0 + 1.0 + 0.75) / total)) < 1e-12  # found cells at 1 scatterer
    assert r["label_counts"]["1"]["recall"] == 0.0 and r["label_counts"]["2"]["recall"] == 1.0
