"""Review (measurement commands): `somv2v bench --json NEW/out.json` passes check_output_file (which says "nothing is
created: the command makes the folder when it writes"), runs every benchmark, and then fails to write the
results: "somv2v bench: NEW/out.json: No such file or directory", rc 2, the JSON lost
(runtime/cli_bench.py _bench writes with Path.write_text, no parent mkdir; evaluate's write_json makes it)."""
import json

import runtime.bench as bench
from runtime.cli import main


def test_bench_json_into_a_folder_not_made_yet_is_written(tmp_path, monkeypatch):
    row = bench.summarize([], 1, 10)
    row["cpu_ms_per_frame"] = {}
    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: [row])   # the graph itself is not this test's matter
    out = tmp_path / "new" / "bench.json"
    rc = main(["bench", "--links", "1", "--seconds", "1", "--no-floors", "--json", str(out)])
    assert rc == 0 and out.is_file()
    assert json.loads(out.read_text())[0]["expected"] == 10
