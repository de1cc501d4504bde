"""Review (measurement commands): a bench row whose stage had no samples (every state of a link count lost, a
graph whose nodes publish no such timing) has NaN percentiles, which the table prints as "nan" and `--json`
writes as the bare token NaN: not JSON (RFC 8259), so jq, JavaScript's JSON.parse and any strict reader refuse the
whole file (runtime/cli_bench.py _bench: json.dumps(res, default=float) with allow_nan left on). Expected: a
strict JSON file (null for a stage with no samples)."""
import json

import runtime.bench as bench
from runtime.cli import main


def _strict(text):
    def refuse(tok):
        raise ValueError(f"not JSON: {tok}")
    return json.loads(text, parse_constant=refuse)


def test_bench_json_is_strict_json_when_a_stage_has_no_samples(tmp_path, monkeypatch):
    row = bench.summarize([], 1, 10)          # 10 frames of one link, all lost
    row["cpu_ms_per_frame"] = {"scar": 12.0}
    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: [row])
    out = tmp_path / "bench.json"
    assert main(["bench", "--links", "1", "--seconds", "1", "--no-floors", "--json", str(out)]) == 0
    doc = _strict(out.read_text())
    assert doc[0]["lost"] == 10
